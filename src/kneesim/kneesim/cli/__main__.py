"""``python -m kneesim.cli``: the ``kneesim`` command."""

import sys

from kneesim.cli import main

sys.exit(main())
