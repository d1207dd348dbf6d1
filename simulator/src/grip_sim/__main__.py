import sys

from grip_sim.cli import main

sys.exit(main())
