"""The long-run benchmark (benchmarks/longrun.py) in CI: an hour of continuous daily life
streamed through the lagged recommended method and through the online one, on the product
path.  Every sample is answered exactly once, in order, with no NaN, memory
stays flat, and the bands stay honest where the split is lost."""
import multiprocessing

import pytest

from benchmarks.longrun import stream as _stream

pytestmark = [pytest.mark.slow, pytest.mark.longrun]


def stream(*args, **kw):
    """benchmarks.longrun.stream in a fresh process: its resident memory is then the
    stream's own, not that of a test worker that ran other tests before (in CI a worker of
    840 MiB grew by 11 MiB over a stream whose own process stays within 1 MiB)."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(_stream, args, kw)


def _check(run, samples):
    assert sum(b.answered for b in run.blocks) == samples
    assert sum(b.nan for b in run.blocks) == 0
    first, last = run.blocks[0], run.blocks[-1]
    # resident memory after the first block: no per-sample growth (keeping each later
    # sample's answer, 6 x 6 covariance and all, would add at least 3.5 MiB; a leaked buffer
    # per sample far more); 8 MiB leaves room for the allocator's own swings
    assert last.rss - first.rss < 8.0, [b.rss for b in run.blocks]


def test_an_hour_of_daily_life_through_the_lagged_method():
    """One hour (180,000 samples) in blocks of 15 minutes.  The arm rests at postures the
    method was not tuned to and its upper-arm / elbow split is often wrong there (measured:
    phi1 off by 0.46-0.60 rad on average per block), but its +-2 sd bands must say so:
    they held both angles 90-94 % of the time in every block; below 85 % they would claim
    a certainty the estimate does not have (issue 26)."""
    run = stream("lagged", hours=1.0, block_h=0.25, chunk_s=60.0)
    _check(run, 3600 * 50)
    for b in run.blocks:
        assert min(b.cover2) >= 0.85, [blk.cover2 for blk in run.blocks]


def test_an_hour_of_daily_life_through_the_online_method():
    """The same hour through the online recommended method, each sample answered at once.
    Its split is lost at rest as the lagged method's is, and with no future in view its
    +-2 sd bands hold less often (measured: both angles 80-90 % per block); below 77 %
    they would claim a certainty the estimate does not have."""
    run = stream("online", hours=1.0, block_h=0.25, chunk_s=20.0)
    _check(run, 3600 * 50)
    for b in run.blocks:
        assert min(b.cover2) >= 0.77, [blk.cover2 for blk in run.blocks]
