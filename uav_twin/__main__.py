import sys

from uav_twin.cli import main

sys.exit(main())
