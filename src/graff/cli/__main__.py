"""``python -m graff.cli``: the same as the ``graff`` command."""

import sys

from graff.cli import main

sys.exit(main())
