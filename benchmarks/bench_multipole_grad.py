"""What the multipole macromodel's gradient costs (project issue 20): value and
value_and_grad (in the parameters) of the EllipticalMultipole deflection, m = 1, 3, 4 at
q = 0.75, on 112 896 points (four 40-pixel cutouts at supersampling 3), beside EPL + shear on
the same points, in one process.

    python benchmarks/bench_multipole_grad.py [--repeat 5]

Printed: the median CPU time of this process per call (ms; the 2-core VM is shared and the
process's own CPU seconds are the steadier number), and the same for three multipole sets
vmapped (the batched starts of a fit).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
from _timing import median_time

import jaxcab  # noqa: F401  (float64)
from jaxcab import EPL, EllipticalMultipole, Shear

N_POINTS = 112_896


def cpu_ms(fn, *args, repeat: int = 5) -> float:
    return 1e3 * median_time(lambda: fn(*args), repeat, clock=time.process_time)


def multipole_sum(p, x, y, orders=(1, 3, 4)):
    """A scalar of the deflection of multipoles of the given orders, parameters p =
    (a_m, phi_m, q, phi)."""
    tot = 0.0
    for m in orders:
        mp = EllipticalMultipole(m=m, a_m=p[0], phi_m=p[1], q=p[2], phi=p[3], theta_E=1.5)
        ax, ay = mp.deflection(x, y)
        tot = tot + jnp.sum(ax * x + ay * y)
    return tot


def epl_shear_sum(p, x, y):
    lens = EPL(theta_E=1.5, t=p[0], q=p[2], phi=p[3]) + Shear(gamma=0.05, phi=p[1])
    ax, ay = lens.deflection(x, y)
    return jnp.sum(ax * x + ay * y)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    r = ap.parse_args().repeat
    x = 1.5 * jax.random.normal(jax.random.PRNGKey(0), (N_POINTS,))
    y = 1.5 * jax.random.normal(jax.random.PRNGKey(1), (N_POINTS,))
    p = jnp.array([0.01, 0.1, 0.75, 0.3])
    print(f"{N_POINTS} points, CPU ms per call (median of {r})")
    print(f"{'deflection':28s} {'value':>8s} {'value+grad':>11s}")
    for name, fn, args in (
        ("EPL + shear", epl_shear_sum, (jnp.array([1.05, 0.1, 0.75, 0.3]),)),
        *((f"multipole m = {m}", lambda p_, x_, y_, m=m: multipole_sum(p_, x_, y_, (m,)),
           (p,)) for m in (1, 3, 4)),
        ("multipoles m = 1, 3, 4", multipole_sum, (p,)),
    ):
        v = cpu_ms(jax.jit(fn), *args, x, y, repeat=r)
        g = cpu_ms(jax.jit(jax.value_and_grad(fn)), *args, x, y, repeat=r)
        print(f"{name:28s} {v:8.1f} {g:11.1f}")
    batch = jnp.stack([p, p * jnp.array([1, 1, 0.98, 1]), p * jnp.array([1, 1, 1.02, 1])])
    g3 = cpu_ms(jax.jit(jax.vmap(jax.value_and_grad(multipole_sum), in_axes=(0, None, None))),
                batch, x, y, repeat=r)
    print(f"{'m = 1, 3, 4 vmapped x 3':28s} {'':8s} {g3:11.1f}  ({g3 / 3:.1f} per set)")


if __name__ == "__main__":
    main()
