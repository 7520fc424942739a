"""jaxcab: JAX-native, differentiable strong-lens modelling of quads with Curved Arc Basis models.

Importing jaxcab switches JAX to float64.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
