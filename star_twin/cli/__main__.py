"""``python -m star_twin.cli``."""
import sys

from star_twin.cli.main import main

sys.exit(main())
