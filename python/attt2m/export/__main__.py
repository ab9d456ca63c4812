"""`python -m attt2m.export ...` = `attt2m export ...` (attt2m.export.run)."""
import sys

from attt2m.export.run import main

sys.exit(main())
