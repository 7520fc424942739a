"""CurvedArcSIE deflection: forward vs reverse-mode gradient, new code vs a frozen old copy.

    .venv/bin/python benchmarks/bench_curved_arc.py [--repeats 20]

On a 40 x 40 cutout at supersampling 3 (14400 points), jitted, for the current
:class:`~jaxcab.mass.curved_arc.CurvedArcSIE` and for ``_OldCurvedArcSIE`` (the implementation
before its gradient was restructured, kept here as a private reference): the deflection, the
gradient of a fixed linear functional of the deflection w.r.t. all the fields, ``vmap`` over
30 parameter sets of the deflection and of its value and gradient, and the autodiff lensing
Hessian. Old and new alternate (``rounds`` times ``median_time`` of ``repeats`` calls each, so a
change of the machine's load hits both): prints the median over rounds (ms), the ratios
new/old and grad/forward, and the largest difference between the old and new outputs.
"""

from __future__ import annotations

import argparse
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from _timing import median_time

import jaxcab  # noqa: F401  (float64)
from jaxcab._checks import as_float
from jaxcab.lensing import hessian
from jaxcab.mass.base import LensProfile, _broadcast
from jaxcab.mass.curved_arc import CurvedArcSIE
from jaxcab.mass.sie import _rotate, _unrotate, sie_deflection_rotated

SIZE, PIX, SUPER, N_SETS = 40, 0.05, 3, 30
FIELDS = dict(
    x0=1.1,
    y0=0.5,
    lambda_rad=0.9,
    lambda_tan=4.0,
    s_tan=0.8,
    phi_tan=0.7,
    dtan_lambda_tan=1.3,
    alpha0_x=0.05,
    alpha0_y=-0.02,
)


# --- frozen reference: CurvedArcSIE as it was (jaxcab/mass/curved_arc.py, commit 37505d8) ---
class _OldCurvedArcSIE(LensProfile):
    x0: float = eqx.field(converter=as_float)
    y0: float = eqx.field(converter=as_float)
    lambda_rad: float = eqx.field(converter=as_float)
    lambda_tan: float = eqx.field(converter=as_float)
    s_tan: float = eqx.field(converter=as_float)
    phi_tan: float = eqx.field(converter=as_float)
    dtan_lambda_tan: float = eqx.field(converter=as_float)
    alpha0_x: float = eqx.field(converter=as_float, default=0.0)
    alpha0_y: float = eqx.field(converter=as_float, default=0.0)

    def _frame(self):
        er_x, er_y = jnp.sin(self.phi_tan), -jnp.cos(self.phi_tan)
        return er_x / self.s_tan, er_y / self.s_tan

    def _epsilon(self):
        den = self.s_tan * self.lambda_tan * (1.0 - self.lambda_tan / self.lambda_rad)
        ok = den != 0.0
        eps = jnp.where(ok, self.dtan_lambda_tan / jnp.where(ok, den, 1.0), 0.0)
        return jnp.clip(eps, -0.99999, 0.99999)

    def _alpha_sie(self, dx, dy):
        eps = self._epsilon()
        phi = self.phi_tan + 0.25 * jnp.pi
        te = (1.0 - self.lambda_rad / self.lambda_tan) / jnp.abs(self.s_tan)
        b = te / jnp.sqrt(1.0 + eps)
        x1, x2 = _rotate(dx, dy, phi)
        a1, a2 = sie_deflection_rotated(x1, x2, b, (1.0 - eps) / (1.0 + eps))
        return _unrotate(a1, a2, phi)

    def deflection(self, x, y):
        x, y = _broadcast(x, y)
        d0x, d0y = self._frame()
        cx, cy = self.x0 - d0x, self.y0 - d0y
        ax, ay = self._alpha_sie(x - cx, y - cy)
        a0x, a0y = self._alpha_sie(d0x, d0y)
        inv = 1.0 / self.lambda_rad
        return (
            inv * (ax - a0x) + (1.0 - inv) * (x - self.x0) + self.alpha0_x,
            inv * (ay - a0y) + (1.0 - inv) * (y - self.y0) + self.alpha0_y,
        )


# --- end of the frozen reference ---


def _grid():
    n = SIZE * SUPER
    u = (np.arange(n) - 0.5 * (n - 1)) * PIX / SUPER
    x, y = np.meshgrid(FIELDS["x0"] + u, FIELDS["y0"] + u)
    return jnp.asarray(x), jnp.asarray(y)


def _sets(cls, rng):
    """N_SETS models stacked along a leading axis (fields jittered around FIELDS)."""
    p = {k: v * (1.0 + 0.1 * rng.uniform(-1.0, 1.0, N_SETS)) for k, v in FIELDS.items()}
    return cls(**p)


def _functions(x, y, wx, wy):
    def forward(m):
        return m.deflection(x, y)

    def scalar(m):
        ax, ay = m.deflection(x, y)
        return jnp.sum(wx * ax + wy * ay)

    def grad(m):
        return jax.grad(scalar)(m)

    def vmap_forward(ms):
        return jax.vmap(forward)(ms)

    def vmap_vg(ms):
        return jax.vmap(jax.value_and_grad(scalar))(ms)

    def hess(m):
        return hessian(m, x, y)

    return dict(forward=forward, grad=grad, vmap30_forward=vmap_forward, vmap30_value_grad=vmap_vg,
                hessian=hess)


def _max_diff(a, b):
    """max |a - b| / max |a| over the leaves of two pytrees."""
    pairs = list(zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))
    diff = max(float(jnp.max(jnp.abs(u - v))) for u, v in pairs)
    return diff / max(float(jnp.max(jnp.abs(u))) for u, _ in pairs)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    x, y = _grid()
    rng = np.random.default_rng(3)
    wx, wy = (jnp.asarray(rng.normal(size=x.shape)) for _ in range(2))
    fns = {k: jax.jit(f) for k, f in _functions(x, y, wx, wy).items()}
    models = {"old": _OldCurvedArcSIE(**FIELDS), "new": CurvedArcSIE(**FIELDS)}
    stacks = {
        "old": _sets(_OldCurvedArcSIE, np.random.default_rng(5)),
        "new": _sets(CurvedArcSIE, np.random.default_rng(5)),
    }
    print(
        f"CurvedArcSIE, {x.size} points ({SIZE}x{SIZE} at supersampling {SUPER}); load "
        f"{os.getloadavg()[0]:.2f}; median of {args.rounds} rounds of {args.repeats} calls (ms)"
    )
    times, outs = {}, {}
    for name, fn in fns.items():
        runs = {"old": [], "new": []}
        for which in runs:
            arg = stacks[which] if name.startswith("vmap") else models[which]
            outs[name, which] = jax.block_until_ready(fn(arg))
        for _ in range(args.rounds):
            for which in runs:
                arg = stacks[which] if name.startswith("vmap") else models[which]
                runs[which].append(median_time(lambda fn=fn, arg=arg: fn(arg), args.repeats))
        for which in runs:
            times[name, which] = 1e3 * float(np.median(runs[which]))
    print(f"{'':20s}{'old':>10s}{'new':>10s}{'new/old':>10s}{'rel. diff':>12s}")
    for name in fns:
        t_old, t_new = times[name, "old"], times[name, "new"]
        diff = _max_diff(outs[name, "old"], outs[name, "new"])
        print(f"{name:20s}{t_old:10.3f}{t_new:10.3f}{t_new / t_old:10.3f}{diff:12.1e}")
    for which in ("old", "new"):
        g = times["grad", which] / times["forward", which]
        v = times["vmap30_value_grad", which] / times["vmap30_forward", which]
        print(f"{which}: grad/forward {g:.2f}, vmap30 value+grad/forward {v:.2f}")
    print(f"load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
