"""`python -m mpcbench` entry point."""
from mpcbench.cli import main

raise SystemExit(main())
