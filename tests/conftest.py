import jax

import qpjax  # noqa: F401  (sets XLA flags before jax starts)

jax.config.update("jax_enable_x64", True)
