"""`python -m steady_cli` runs the `steady` command."""

import sys

from steady_cli.main import main

sys.exit(main())
