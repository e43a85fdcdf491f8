import sys

from asr_swarm.cli import main

sys.exit(main())
