"""``python -m training.cli``: the ``hrc`` command line."""

import sys

from training.cli import main

sys.exit(main())
