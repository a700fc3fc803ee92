import sys

from sysid.evaluate._cli import main

sys.exit(main())
