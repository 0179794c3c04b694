"""`python -m steady_api` is `steady-api`."""

import sys

from steady_api.cli import main

sys.exit(main())
