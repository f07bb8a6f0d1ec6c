"""Progress lines (common.progress) of training, stage 2 and the evaluation when stderr is not a terminal."""

from __future__ import annotations

import csv
import logging
import re
import sys

import pytest
import torch

from common.errors import InputError
from common import progress as pg
from recon.train.config import TrainConfig
from recon.train.loop import train
from tests.recon.test_train import TINY, CoordItems
from tests.shardfixtures import make_fake_build

LINE = re.compile(r"train coord: (\d+)/(\d+) steps \(\d+%\), epoch (\d+)/(\d+), batch (\d+)/(\d+), "
                  r"[\d.e+-]+ steps/s, loss ([\d.]+), ETA \S+$")


def _lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == pg.LOGGER]


@pytest.fixture
def not_a_terminal(monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)


def test_lines_at_the_interval_with_rate_loss_and_eta(caplog):
    now = [0.0]
    p = pg.ProgressLog("job", 10, "item", every=5, clock=lambda: now[0])
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        now[0] = 1.0
        p.update(1, loss=2.0)                       # 1 s after the start: no line yet
        now[0] = 5.0
        p.update(1, "part a", loss=4.0)
        now[0] = 6.0
        p.update(1)
        now[0] = 12.0
        p.update(2)
        p.close()
    assert _lines(caplog) == ["job: 2/10 items (20%), part a, 0.4 items/s, loss 3.00000, ETA 20s",
                              "job: 5/10 items (50%), 0.417 items/s, ETA 12s",
                              "job: done, 5/10 items in 12s"]


def test_a_resumed_loop_counts_its_rate_from_where_it_started(caplog):
    now = [100.0]
    p = pg.ProgressLog("job", 100, "step", every=0, done=40, clock=lambda: now[0])
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        now[0] = 110.0
        p.update(20)
    assert _lines(caplog) == ["job: 60/100 steps (60%), 2 steps/s, ETA 20s"]


def test_disabled_logs_nothing_and_bad_intervals_are_refused(caplog):
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        p = pg.ProgressLog("job", 3, "item", every=0, enabled=False)
        p.update(3)
        p.close()
    assert _lines(caplog) == []
    for bad in (-1, float("nan"), 10**6, "soon"):
        with pytest.raises(InputError, match="--progress-every"):
            pg.check_every(bad)
    assert [pg.duration(s) for s in (0, 4.74, 9.96, 59.4, 61, 3599, 3600 * 2 + 300, 86400 * 3 + 4 * 3600,
                                     float("inf"))] == \
        ["0.0s", "4.7s", "10s", "59s", "1m01s", "59m59s", "2h05m", "3d04h", "?"]


def _cfg(**kw):
    return TrainConfig(**{**dict(net_size=TINY, epochs=2, decay_epochs=1, batch_size=4, lr=2e-3, seed=3,
                                    device="cpu", progress_every=0), **kw})


@pytest.fixture(scope="module")
def coord_data():
    return {"train": CoordItems(10, seed=1), "test": CoordItems(3, seed=2)}


def test_training_logs_a_line_per_step_at_interval_0(tmp_path, coord_data, caplog, not_a_terminal):
    torch.set_num_threads(1)
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        res = train("coord", coord_data, tmp_path / "run", _cfg())
    assert res["finished"] and res["step"] == 6
    lines = _lines(caplog)
    assert len(lines) == 7 and lines[-1].startswith("train coord: done, 6/6 steps in ")
    got = [LINE.match(x) for x in lines[:-1]]
    assert all(got), lines
    pos = [tuple(int(g) for g in m.groups()[:6]) for m in got]
    assert pos == [(s, 6, 1 + (s - 1) // 3, 2, 1 + (s - 1) % 3, 3) for s in range(1, 7)]
    # at interval 0 each line's loss is its step's: the epoch means are loss.csv's
    rows = [r for r in csv.DictReader(open(tmp_path / "run" / "loss.csv")) if r["scope"] == "epoch"]
    losses = [float(m.group(7)) for m in got]
    for e in range(2):
        assert sum(losses[3 * e:3 * e + 3]) / 3 == pytest.approx(float(rows[e]["train_loss"]), abs=1e-5)


def test_a_resumed_run_and_a_terminal_and_quiet(tmp_path, coord_data, caplog, monkeypatch):
    torch.set_num_threads(1)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        train("coord", coord_data, tmp_path / "run", _cfg(max_epochs=1))
        caplog.clear()
        train("coord", coord_data, tmp_path / "run", _cfg())
        assert [LINE.match(x).groups()[:2] for x in _lines(caplog)[:-1]] == [("4", "6"), ("5", "6"), ("6", "6")]
        caplog.clear()
        train("coord", coord_data, tmp_path / "quiet", _cfg(quiet=True))
        assert _lines(caplog) == []
        monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)  # a bar instead
        train("coord", coord_data, tmp_path / "bar", _cfg(epochs=1, decay_epochs=0))
        assert _lines(caplog) == []


def test_stage2_and_evaluate_log_their_progress(tmp_path, caplog, monkeypatch, not_a_terminal):
    from recon.evaluation import scoring as ev
    from recon.data import stage2_build as s2

    build = make_fake_build(tmp_path / "b", n_models=3, views=2, res=16)

    class Zeros(torch.nn.Module):
        def forward(self, x):
            return torch.zeros(x.shape[0], 3, *x.shape[2:])

    monkeypatch.setattr(s2, "load_net", lambda run, device: (Zeros(), {}))
    with caplog.at_level(logging.INFO, logger=pg.LOGGER):
        s2.make_stage2(build, "g", "b", tmp_path / "s2", s2.Stage2Options(batch_size=2, progress=True, progress_every=0))
        # 2 train models x 2 views x 2 nets (bad, and good to measure the gap) + 1 test model x 1 view
        assert _lines(caplog)[-1].startswith("stage2: done, 9/9 views in ")
        assert re.match(r"stage2: \d/9 views \(\d+%\), [\d.e+-]+ views/s, ETA \S+$", _lines(caplog)[0])
        caplog.clear()
        ev.evaluate(build, [], None,
                    ev.EvaluateOptions(oracle=True, split="all", icp=False, batch_size=2, progress_every=0))
        assert [x.split(" (")[0] for x in _lines(caplog)[:-1]] == ["evaluate: 2/3 models", "evaluate: 3/3 models"]
        caplog.clear()
        ev.evaluate(build, [], None, ev.EvaluateOptions(oracle=True, split="all", icp=False, progress=False, progress_every=0))
        assert _lines(caplog) == []
