"""``python -m service.bench``: runs service.bench.gates."""

import sys

from service.bench.gates import main

if __name__ == "__main__":
    sys.exit(main())
