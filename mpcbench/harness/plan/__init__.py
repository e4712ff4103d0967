"""Planning: suite files parsed and validated (`suites`, `checks`) and expanded into cell specs
(`expand`); the run-time estimates of a plan live with the runner's dry run."""
