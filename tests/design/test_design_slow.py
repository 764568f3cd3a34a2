"""ident.design with its compiled programs: exact gradients against finite differences.

The design written by ``hipsim design-excitation`` and run through ``hipsim generate
--profile`` (the files, the profile loading back as the designed series, the rig following
it) is checked at full size by the README tour (tests/cli/test_cli_tour.py)."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ident.design.constraints import CONSTRAINT_NAMES
from ident.design.criterion import NoiseModel, make_problem
from ident.design.limits import RigLimits
from ident.design.optimise import DesignConfig, objective, random_starts
from ident.model.regressor import default_spec
from ident.workflow.identify_run import mapped_truth

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def setup():
    from ctrl.rig.true_rig import default_true_params

    p, tp, spec = ident.default_params(), default_true_params(), default_spec()
    lim = RigLimits()
    prob = make_problem(p, spec, mapped_truth(tp, spec), tp, lim, NoiseModel())
    return p, tp, prob, lim


def test_exact_gradient_matches_finite_differences(setup):
    # criterion D through the whole objective; the A criterion's own gradient is checked
    # in the fast tier (test_a_criterion_gradient_matches_finite_differences), the rest of
    # the objective is the same program
    p, tp, prob, lim = setup
    cfg = DesignConfig(n_harmonics=1, period=1.0, cycles=2, n_grid=8)
    z = jnp.asarray(random_starts(cfg, lim, 1)[0])
    z = z.at[3:9].multiply(3.0)  # larger motion: some constraints active
    lam = jnp.full((3 * cfg.grid, len(CONSTRAINT_NAMES)), 5.0)
    per = jnp.asarray(1000.0 * cfg.period * cfg.cycles / cfg.grid)
    # one program for the value, its gradient and the constraints (jitted: op by op the
    # objective takes 12 s to dispatch, compiled 3.5 s)
    vg = jax.jit(jax.value_and_grad(
        lambda zz: objective(zz, lam, jnp.asarray(30.0), per, prob, lim, cfg, 1), has_aux=True))
    (f0, (_, gcon)), g = vg(z)
    # the augmented-Lagrangian term max(0, lam + mu g) is in play at some samples, not others
    active = np.asarray(lam + 30.0 * gcon > 0)
    assert np.isfinite(float(f0)) and active.any() and not active.all()
    h = 1e-6
    # the same program at the perturbed points (compiling the value alone would cost more
    # than its 24 evaluations of well under a millisecond each)
    fd = np.array([(float(vg(z.at[i].add(h))[0][0]) - float(vg(z.at[i].add(-h))[0][0]))
                   / (2 * h) for i in range(z.shape[0])])
    # central differences: truncation ~ h^2 |f'''| and rounding ~ 1e-16 |f| / h ~ 1e-9 here;
    # 1e-5 relative to the largest component leaves room for the max() kinks of the penalty
    scale = np.max(np.abs(fd))
    np.testing.assert_allclose(np.asarray(g), fd, atol=1e-5 * scale)
