"""python -m soapy_pwfs."""

import sys

from soapy_pwfs.cli import main

sys.exit(main())
