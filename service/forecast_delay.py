"""The former name of service.research.forecast_delay:
``python -m service.forecast_delay`` still runs it."""

import sys

from service.research.forecast_delay import main

if __name__ == "__main__":
    sys.exit(main())
