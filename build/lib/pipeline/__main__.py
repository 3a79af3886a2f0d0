"""`python -m pipeline` is the `droplets` command."""

import sys

from .cli import main

sys.exit(main())
