"""The run record bounded in memory (gcs.record.Record keep_s, `gcs --record-keep`): pure functions on
synthetic ticks; the service's use of it is flown in tests/test_gcs_service.py."""
import numpy as np
import pytest

from quadswarm.gcs.record import Record, Tick, read_csv

pytestmark = pytest.mark.fast
RATE_HZ = 20.0


def _tick(t: float, sep: float, followers=(2, 3)) -> Tick:
    n = len(followers)
    pos = np.array([[0.0, 0.0, -3.0]] + [[1.5 * np.cos(k), 1.5 * np.sin(k), -3.0] for k in range(n)])
    return Tick(t, 0, -1, 1, (1,) + tuple(followers), pos, pos.copy(), tuple(followers), np.zeros(n), np.zeros(n),
                np.full(n, 1.5), np.zeros(n), sep, (1, followers[0]))


def _ticks(seconds: float):
    # the closest approach (0.7 m) early on, and follower 4 only early: both must outlive their ticks
    for k in range(int(seconds * RATE_HZ)):
        t = k / RATE_HZ
        yield _tick(t, 0.7 if k == 10 else 1.2, (2, 3, 4) if t < 5 else (2, 3))


@pytest.mark.parametrize("spill", [False, True])
def test_a_bounded_record_holds_its_window_and_keeps_the_run(tmp_path, spill):
    rec = Record(keep_s=10.0, spill=spill)
    for k in _ticks(120.0):
        rec.add(k)
        assert k.t - rec.ticks[0].t <= 11.0 + 1e-9          # keep_s and one batch of 10 %
    assert rec.dropped > 0 and len(rec.ticks) + rec.dropped == 120 * RATE_HZ
    assert rec.all_followers() == [2, 3, 4]
    assert rec.closest_pair() == (0.7, (1, 2), 0.5)
    path = tmp_path / "run.csv"
    rec.write_csv(str(path))
    cols = read_csv(str(path))
    t = cols["t"]
    assert np.all(np.diff(t) > 0)
    if spill:       # every tick of the run, in order: the dropped ones came back from disk
        assert len(t) == 120 * RATE_HZ and t[0] == 0.0 and "R_4" in cols
        assert np.nanmin(cols["sep_min"]) == 0.7
    else:           # only what is held
        assert len(t) == len(rec.ticks) and t[0] == rec.ticks[0].t


def test_an_unbounded_record_drops_nothing():
    rec = Record()
    for k in _ticks(60.0):
        rec.add(k)
    assert rec.dropped == 0 and len(rec.ticks) == 60 * RATE_HZ and rec.ticks[0].t == 0.0
