"""`python -m steady_cli` runs the `steady` command."""

import sys

from .main import main

sys.exit(main())
