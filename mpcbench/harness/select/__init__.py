"""Selection: the scoring rule (`score`), the pick (`selection`), the deployment file written
(`deployment_file`) and read back into a controller (`deploy`, `load_controller`)."""
