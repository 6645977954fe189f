"""``python -m drake_fdi.cli``: the ``drake-fdi`` command."""

import sys

from drake_fdi.cli import main

sys.exit(main())
