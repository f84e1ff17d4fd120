"""Checkpoints of the streamed product path: for every online and lagged method of the
registry, a stream restored from a snapshot taken mid-recording and fed the rest of the
samples answers exactly as the uninterrupted stream does."""
import numpy as np
import pytest

import limbkin
from limbkin import registry
from limbkin.health import GuardedStream
from limbkin.model import LimbModel
from limbkin.simulate import simulate

I2A = LimbModel.preset("I2A")


@pytest.mark.parametrize("method", registry.names("online") + registry.names("lagged"))
def test_a_restored_checkpoint_continues_bit_for_bit(method):
    r = simulate(I2A, 6.0, 50.0, 2, motion="reaching")
    Z = r.Z.copy()
    Z[100:130, 1] = np.nan                       # a stretch of missing channel across the cut
    mode = registry.METHODS[method].kind
    kw = {"n_particles": 200} if registry.METHODS[method].default_particles else {}
    s = limbkin.stream(I2A, mode, method=method, seed=7, **kw)
    for k in range(120):
        s.push(Z[k], r.time[k])
    blob = s.snapshot()
    s2 = GuardedStream.restore(blob)
    a, b = [], []
    for k in range(120, len(r.time)):
        a += s.push(Z[k], r.time[k])
        b += s2.push(Z[k], r.time[k])
    a += s.flush()
    b += s2.flush()
    assert len(a) == len(b) and len(a) > 0
    for x, y in zip(a, b):
        assert x.estimate.time == y.estimate.time and x.flags == y.flags
        np.testing.assert_array_equal(x.estimate.mean, y.estimate.mean)
        np.testing.assert_array_equal(x.estimate.cov, y.estimate.cov)


def test_restore_refuses_what_is_not_a_checkpoint():
    import pickle

    with pytest.raises(TypeError, match="checkpoint"):
        GuardedStream.restore(pickle.dumps({"a": 1}))


@pytest.mark.parametrize("method, passes", [("lag-smoother", 2), ("refit-pool", 3)])
def test_a_checkpoint_taken_while_a_sliced_solve_is_pending_continues_bit_for_bit(method, passes):
    """fit_passes > 0: the snapshot holds a solve half done (its inputs and passes so far);
    the restored stream runs those passes again and then answers as the original, at the
    same samples (a solve begun afresh would end later)."""
    r = simulate(I2A, 6.0, 50.0, 3, motion="reaching")
    mode = registry.METHODS[method].kind
    kw = {"n_particles": 200} if registry.METHODS[method].default_particles else {}
    s = limbkin.stream(I2A, mode, method=method, seed=7, fit_passes=passes, **kw)
    for k in range(110):
        s.push(r.Z[k], r.time[k])
    solver = s.est.solver if hasattr(s.est, "solver") else s.est.gated.refit.solver
    assert solver.pending                         # the cut falls inside a solve
    s2 = GuardedStream.restore(s.snapshot())
    a, b = [], []
    for k in range(110, len(r.time)):
        a += [(k, x) for x in s.push(r.Z[k], r.time[k])]
        b += [(k, x) for x in s2.push(r.Z[k], r.time[k])]
    a += [(None, x) for x in s.flush()]
    b += [(None, x) for x in s2.flush()]
    assert len(a) == len(b) > 0
    for (ka, x), (kb, y) in zip(a, b):
        assert ka == kb and x.estimate.time == y.estimate.time and x.flags == y.flags
        np.testing.assert_array_equal(x.estimate.mean, y.estimate.mean)
        np.testing.assert_array_equal(x.estimate.cov, y.estimate.cov)
