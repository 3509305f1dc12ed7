"""``python -m server.cli ARGS``: the ``ohrc`` command."""

import sys

from server.cli import main

sys.exit(main())
