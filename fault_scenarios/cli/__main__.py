"""``python -m fault_scenarios.cli``: the ``rcm-bench`` command."""

import sys

from fault_scenarios.cli import main

sys.exit(main())
