"""The long-run benchmark (benchmarks/longrun.py), short: minutes of continuous daily life
streamed through the online and lagged recommended methods on the product path.  Every
sample is answered exactly once, in order, with no NaN, and memory stays flat."""
import pytest

from benchmarks.longrun import stream

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("mode", ["lagged", "online"])
def test_a_long_stream_answers_every_sample_with_flat_memory(mode):
    run = stream(mode, hours=4 / 60, block_h=1 / 60, chunk_s=20.0)
    assert sum(b.answered for b in run.blocks) == 4 * 60 * 50
    assert sum(b.nan for b in run.blocks) == 0
    first, last = run.blocks[0], run.blocks[-1]
    # resident memory after the first minute: no per-sample growth (keeping each of the
    # 9000 later samples' answer, 6 x 6 covariance and all, would add 3.5 MiB; a leaked
    # buffer per sample far more); 8 MiB leaves room for the allocator's own swings
    assert last.rss - first.rss < 8.0, [b.rss for b in run.blocks]
