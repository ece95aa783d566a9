"""The former name of service.research.solver_soak:
``python -m service.solver_soak`` still runs it."""

import sys

from service.research.solver_soak import main

if __name__ == "__main__":
    sys.exit(main())
