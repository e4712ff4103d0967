"""`python -m mpcbench` entry point."""

from mpcbench.cli.main import main

raise SystemExit(main())
