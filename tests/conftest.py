import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def mock():
    """The small mock most fit tests share (a 90 x 90 frame, 16-pixel cutouts, a Sérsic host);
    a module that needs another defines its own ``mock``."""
    from jaxcab.mocks import make_mock

    return make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=1, source="sersic", source_size_scale=0.3)
