import sys

from sysid.fit import main

sys.exit(main())
