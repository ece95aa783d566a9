"""The former name of service.research.strategy_report:
``python -m service.strategy_report`` still runs it."""

import sys

from service.research.strategy_report import main

if __name__ == "__main__":
    sys.exit(main())
