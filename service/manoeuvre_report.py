"""The former name of service.research.manoeuvre_report:
``python -m service.manoeuvre_report`` still runs it."""

import sys

from service.research.manoeuvre_report import main

if __name__ == "__main__":
    sys.exit(main())
