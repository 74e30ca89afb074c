"""qpjax's benchmark suites (``python -m benchmarks`` lists them).

qpjax is imported first: it sets the XLA CPU flag before jax starts and imports
MJX quietly, whichever suite module is run.
"""

import qpjax  # noqa: F401
