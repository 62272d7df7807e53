import sys

from ballu_rt.cli import main

sys.exit(main())
