"""Studies built on runs: the paper reproduction and the backend cross-check."""
