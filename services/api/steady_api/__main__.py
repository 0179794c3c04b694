"""`python -m steady_api` is `steady-api`."""

import sys

from .cli import main

sys.exit(main())
