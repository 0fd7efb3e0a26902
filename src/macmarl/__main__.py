import sys

from macmarl.cli import main

sys.exit(main())
