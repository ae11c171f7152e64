import sys

from uavctl.cli import main

if __name__ == "__main__":  # `python -m uavctl`; importing the module runs nothing
    sys.exit(main())
