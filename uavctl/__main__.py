import sys

from uavctl.cli import main

sys.exit(main())
