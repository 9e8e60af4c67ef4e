"""Test-suite setup: the analytic references in ``tests/references`` are importable as
``references`` in every pytest import mode."""

import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
