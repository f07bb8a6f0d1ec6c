"""Options declared once (common.options) and the recon commands' parsers made from them.

The expected values of the command tests are what the hand-written parsers the
declarations replaced gave for the same argument lists: the keyword arguments each
command's work function received, the flags each command takes, the errors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pytest
import torch

from common.errors import ArgumentParser, InputError
from common.options import add_options, flag_of, from_args, help_text, marked, option
from recon.evaluation import scoring as ev
from recon.inference import image_to_cloud as pr
from recon.data import stage2_build as s2
from recon.train.config import TrainConfig
from recon.commands import evaluate as evaluate_command
from recon.commands import predict as predict_command
from recon.commands import stage2 as stage2_command
from recon.commands import train as train_command


@dataclass(kw_only=True)
class Toy:
    name: str = option(positional=True, help="a name")
    folder: str = option(help="a folder")
    count: int = option(3, range=(1, 10), unit="items", marks=("resume",), help="how many")
    rate: float | None = option(None, range=(0, 1), above=True, unit="1/s", default_text="automatic",
                                help="a rate")
    mode: str = option("a", choices=("a", "b"), marks=("resume", "other"), help="a mode")
    files: list[str] = option(default_factory=list, nargs="*", help="some files")
    check: bool = option(True, flag="--no-check", negate=True, help="check things")
    again: bool = option(True, help="do it again")
    loud: bool = option(False, help="say more")
    hidden: tuple = option((1, 2), cli=False, marks=("resume",), help="not an option")
    plain: int = dataclasses.field(default=7)


def _toy_parser() -> ArgumentParser:
    p = ArgumentParser(prog="toy")
    add_options(p, Toy)
    return p


def test_parse_back_into_the_dataclass():
    t = from_args(Toy, _toy_parser().parse_args(["x", "--folder", "f"]))
    assert t == Toy(name="x", folder="f")
    assert (t.count, t.rate, t.mode, t.files, t.check, t.again, t.loud, t.hidden, t.plain) == \
        (3, None, "a", [], True, True, False, (1, 2), 7)
    t = from_args(Toy, _toy_parser().parse_args(
        ["y", "--folder", "g", "--count", "10", "--rate", "0.5", "--mode", "b", "--files", "p", "q",
         "--no-check", "--no-again", "--loud"]), plain=8)
    assert (t.name, t.count, t.rate, t.mode, t.files, t.check, t.again, t.loud, t.plain) == \
        ("y", 10, 0.5, "b", ["p", "q"], False, False, True, 8)


@pytest.mark.parametrize("argv, culprit, problem", [
    (["x"], "toy", "--folder"),                                   # required
    (["x", "--folder", "f", "--count", "0"], "--count", "must be in 1..10, got 0"),
    (["x", "--folder", "f", "--count", "2.5"], "--count", "expected an integer"),
    (["x", "--folder", "f", "--rate", "0"], "--rate", "> 0..1"),     # strictly above
    (["x", "--folder", "f", "--rate", "inf"], "--rate", "finite"),
    (["x", "--folder", "f", "--mode", "c"], "--mode", "invalid choice"),
    (["x", "--folder", "f", "--hidden", "1"], "toy", "unrecognized arguments: --hidden"),
    (["x", "--folder", "f", "--plain", "1"], "toy", "unrecognized arguments: --plain"),
])
def test_bad_values_are_one_line_naming_the_option(argv, culprit, problem):
    with pytest.raises(InputError) as e:
        _toy_parser().parse_args(argv)
    assert e.value.culprit == culprit and problem in e.value.problem


def test_marks_flags_and_help():
    assert marked(Toy, "resume") == ("count", "mode", "hidden")
    assert marked(Toy, "other") == ("mode",)
    assert flag_of(Toy, "count") == "--count" and flag_of(Toy, "check") == "--no-check"
    with pytest.raises(KeyError):
        flag_of(Toy, "plain")
    f = {f.name: f for f in dataclasses.fields(Toy)}

    def text(name):
        return help_text(f[name], f[name].metadata["option"]).replace("%%", "%")

    assert text("count") == "how many [items, 1..10] (default: 3)"
    assert text("rate") == "a rate [1/s, > 0..1] (default: automatic)"
    assert text("folder") == "a folder (required)"
    assert text("check") == "check things (default: on; --no-check turns it off)"
    assert text("loud") == "say more (default: off)"
    assert text("files") == "some files (default: none)"


# ----------------------------------------------------------------------------
# the recon commands: the same flags, defaults and parsed values as the hand-written parsers


def _recorder(monkeypatch, module, name, ret):
    got = {}

    def work(*args, **kwargs):
        got.update(args=args, kwargs=kwargs)
        return ret

    monkeypatch.setattr(module, name, work)
    return got


def _plain(v):
    return str(v) if isinstance(v, torch.device) else v


TRAIN_DEFAULTS = {"preset": "cpu-small", "net_size": None, "epochs": None, "decay_epochs": None, "lr": None,
                  "batch_size": None, "betas": (0.5, 0.999), "ema": 0.0, "views": "all", "seed": 0, "device": "auto",
                  "amp": False, "channels_last": True, "amp_dtype": "bfloat16", "workers": 0, "threads": 0, "resume": True,
                  "log_every": 0, "save_every": 0, "max_steps": None, "max_epochs": None, "coord_loss": "masked",
                  "background_weight": 0.1, "mask_head": False, "evaluate": True, "eval_split": "test",
                  "quiet": False}

TRAIN_ALL = ["--preset", "paper", "--epochs", "7", "--decay-epochs", "3", "--max-epochs", "2", "--max-steps", "9",
             "--batch-size", "8", "--lr", "0.5", "--n-down", "3", "--views", "one", "--seed", "11", "--device", "cpu",
             "--amp", "--no-channels-last", "--amp-dtype", "float16", "--workers", "2", "--threads", "3", "--no-resume", "--log-every",
             "4", "--save-every", "5", "--coord-loss", "plain", "--background-weight", "0.5", "--mask-head",
             "--no-eval", "--eval-split", "val", "--quiet"]
TRAIN_ALL_CONFIG = {"preset": "paper", "epochs": 7, "decay_epochs": 3, "max_epochs": 2, "max_steps": 9,
                    "batch_size": 8, "lr": 0.5, "views": "one", "seed": 11, "device": "cpu", "amp": True,
                    "channels_last": False, "amp_dtype": "float16", "workers": 2, "threads": 3, "resume": False, "log_every": 4,
                    "save_every": 5, "coord_loss": "plain", "background_weight": 0.5, "mask_head": True,
                    "evaluate": False, "eval_split": "val", "quiet": True,
                    "net_size": {"n_down": 3, "base": 64, "max_channels": 512, "dropout_inner": 3}}


@pytest.mark.parametrize("extra, want", [
    ([], {}),
    (TRAIN_ALL, TRAIN_ALL_CONFIG),
    (["--base", "8", "--resume"], {"net_size": {"n_down": 6, "base": 8, "max_channels": 128, "dropout_inner": 1}}),
    (["--base", "8", "--n-down", "2", "--preset", "paper"],
     {"preset": "paper", "net_size": {"n_down": 2, "base": 8, "max_channels": 512, "dropout_inner": 3}}),
])
def test_train_command_gives_the_config_of_before(tmp_path, monkeypatch, extra, want):
    got = _recorder(monkeypatch, train_command, "train", {"ok": 1})
    (tmp_path / "d").mkdir()
    assert train_command.main(["mdcn", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "o"), *extra]) == 0
    kind, data, out, cfg = got["args"]
    assert (kind, data, out) == ("mdcn", str(tmp_path / "d"), str(tmp_path / "o"))
    config = dataclasses.asdict(cfg)
    assert config.pop("progress_every") == 30.0
    assert config == {**TRAIN_DEFAULTS, **want}


@pytest.mark.parametrize("module, fn, argv, ret, want", [
    (stage2_command, "make_stage2", ["--data", "D", "--good", "g", "--bad", "b", "--out", "O"],
     {"rows": {}, "shards": [], "gap": {"figures": {}}, "failures": []},
     {"data": "D", "good_run": "g", "bad_run": "b", "out": "O", "U": 5, "batch_size": 16, "rows_per_shard": 32,
      "device": "cpu", "train_views": "all", "eval_views": "one", "measure_good_on_train": True,
      "overwrite": False, "progress": True}),
    (stage2_command, "make_stage2", ["--data", "D", "--good", "g", "--bad", "b", "--out", "O", "--U", "3", "--batch-size", "4",
                         "--rows-per-shard", "7", "--device", "cpu", "--train-views", "one", "--eval-views", "all",
                         "--no-good-on-train", "--overwrite"],
     {"rows": {}, "shards": [], "gap": {"figures": {}}, "failures": []},
     {"data": "D", "good_run": "g", "bad_run": "b", "out": "O", "U": 3, "batch_size": 4, "rows_per_shard": 7,
      "device": "cpu", "train_views": "one", "eval_views": "all", "measure_good_on_train": False,
      "overwrite": True, "progress": True}),
    (evaluate_command, "evaluate", ["--data", "D", "--out", "O"], {"n_models": 0, "methods": [], "groups": {}},
     {"data": "D", "runs": [], "out": "O", "oracle": False, "split": "test", "limit": None, "icp": True, "view": 0,
      "device": "cpu", "batch_size": 8, "scale_fusion": True, "filter_ablation": False, "U": 5, "progress": True,
      "icp_iterations": 1000, "icp_sample": 6000, "icp_reference": "dense", "jobs": 1, "backend": "loky",
      "scheduler": None, "nn": "auto"}),
    (evaluate_command, "evaluate", ["--data", "D", "--out", "O", "--runs", "a", "--oracle", "--filter-ablation", "--split", "all",
                      "--limit", "3", "--no-icp", "--icp-iterations", "7", "--icp-sample", "9", "--view", "1",
                      "--icp-reference", "scored", "--jobs", "3", "--backend", "dask", "--scheduler", "tcp://h:1",
                      "--nn", "kdtree", "--device", "cpu", "--batch-size", "2", "--U", "4", "--no-fusion-scaling", "--quiet"],
     {"n_models": 0, "methods": [], "groups": {}},
     {"data": "D", "runs": ["a"], "out": "O", "oracle": True, "split": "all", "limit": 3, "icp": False, "view": 1,
      "device": "cpu", "batch_size": 2, "scale_fusion": False, "filter_ablation": True, "U": 4, "progress": False,
      "icp_iterations": 7, "icp_sample": 9, "icp_reference": "scored", "jobs": 3, "backend": "dask",
      "scheduler": "tcp://h:1", "nn": "kdtree"}),
    (predict_command, "predict", ["img.png", "--runs", "a", "--out", "c.ply"],
     {"n_points": 0, "method": "m", "ply": "a.ply", "png": "a.png"},
     {"image": "img.png", "runs": ["a"], "out": "c.ply", "mask": None, "background": "auto", "resize": False,
      "method": "auto", "device": "cpu", "tolerance": 16, "margin": 0.1}),
    (predict_command, "predict", ["img.png", "--runs", "a", "b", "--out", "c.ply", "--mask", "m.png", "--background", "white",
                     "--tolerance", "0", "--resize", "--margin", "0.25", "--method", "S_d", "--device", "cpu"],
     {"n_points": 0, "method": "m", "ply": "a.ply", "png": "a.png"},
     {"image": "img.png", "runs": ["a", "b"], "out": "c.ply", "mask": "m.png", "background": "white",
      "resize": True, "method": "S_d", "device": "cpu", "tolerance": 0, "margin": 0.25}),
])
def test_inference_commands_pass_what_they_did_before(monkeypatch, module, fn, argv, ret, want):
    got = _recorder(monkeypatch, module, fn, ret)
    assert module.main(argv) == 0
    *folders, options = got["args"]
    names = {stage2_command: ("data", "good_run", "bad_run", "out"), evaluate_command: ("data", "runs", "out"),
             predict_command: ("image", "runs", "out")}[module]
    kwargs = {k: _plain(v) for k, v in dataclasses.asdict(options).items()}
    if module is not predict_command:
        assert kwargs.pop("progress_every") == 30.0
    if module is evaluate_command:  # not options of the command
        assert (kwargs.pop("fusion"), kwargs.pop("thresholds")) == (None, ev.metrics.FSCORE_THRESHOLDS)
    if module is stage2_command and "--device" not in argv:  # stage2's default: auto
        from recon.device import resolve_device

        want = {**want, "device": str(resolve_device("auto"))}
    assert {**dict(zip(names, folders)), **kwargs} == want


#: the flags of each command (the former parsers' and ``--progress-every``)
FLAGS = {
    "train": ["--data", "--out", "--preset", "--epochs", "--decay-epochs", "--max-epochs", "--max-steps",
              "--batch-size", "--lr", "--ema", "--n-down", "--base", "--views", "--seed", "--device", "--amp", "--no-channels-last", "--amp-dtype",
              "--workers", "--threads", "--resume", "--no-resume", "--log-every", "--save-every", "--coord-loss",
              "--background-weight", "--mask-head", "--no-eval", "--eval-split", "--quiet",
              "--progress-every"],
    "stage2": ["--data", "--good", "--bad", "--out", "--U", "--batch-size", "--rows-per-shard", "--device",
               "--train-views", "--eval-views", "--no-good-on-train", "--overwrite", "--progress-every"],
    "evaluate": ["--data", "--runs", "--out", "--oracle", "--filter-ablation", "--split", "--limit", "--no-icp",
                 "--icp-iterations", "--icp-sample", "--icp-reference", "--view", "--device", "--batch-size", "--U",
                 "--no-fusion-scaling", "--quiet", "--progress-every", "--jobs", "--backend", "--scheduler", "--nn"],
    "predict": ["--runs", "--out", "--mask", "--background", "--tolerance", "--resize", "--margin", "--method",
                "--device"],
}
PARSERS = {"train": train_command.build_parser, "stage2": stage2_command.build_parser,
           "evaluate": evaluate_command.build_parser, "predict": predict_command.build_parser}
MAINS = {"train": train_command.main, "stage2": stage2_command.main, "evaluate": evaluate_command.main,
         "predict": predict_command.main}


@pytest.mark.parametrize("command", list(FLAGS))
def test_help_lists_every_flag_with_its_default_and_unit(command, capsys):
    parser = PARSERS[command]()
    flags = [s for a in parser._actions for s in a.option_strings if s not in ("-h", "--help")]
    assert sorted(flags) == sorted(FLAGS[command])
    with pytest.raises(SystemExit) as e:
        MAINS[command](["--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for flag in FLAGS[command]:
        assert f" {flag}" in text, flag
    for a in parser._actions:
        if a.option_strings and a.dest != "help":
            assert "(required)" in a.help if a.required else "(default: " in a.help, a.dest
    assert text.count("(default: ") == sum(1 for a in parser._actions if a.option_strings and not a.required
                                             and a.dest != "help")
    units = {"train": ["[steps, 0..1000000000]", "[items, 1..4096]", "[s, 0..86400] (default: 30.0)"],
             "stage2": ["[sub-pixels per side, 1..16] (default: 5)", "[input views, 1..4096] (default: 16)"],
             "evaluate": ["[models, 1..4096] (default: 8)", "[sub-pixels per side, 1..16] (default: 5)"],
             "predict": ["[grey levels, 0..255] (default: 16)"]}[command]
    helps = " ".join(a.help for a in parser._actions)
    for unit in units:
        assert unit in helps, unit


def test_the_resume_check_covers_the_settings_it_did():
    assert set(marked(TrainConfig, "resume_check")) == {
        "preset", "net_size", "epochs", "decay_epochs", "lr", "batch_size", "betas", "views", "seed", "coord_loss",
        "background_weight", "amp", "amp_dtype", "mask_head", "ema"}


@pytest.mark.parametrize("options, fn, command", [
    (s2.Stage2Options, s2.make_stage2, stage2_command.Stage2Command),
    (ev.EvaluateOptions, ev.evaluate, evaluate_command.EvaluateCommand),
    (pr.PredictOptions, pr.predict, predict_command.PredictCommand)])
def test_each_function_takes_its_options_object(options, fn, command):
    import inspect

    params = inspect.signature(fn).parameters
    folders = [f.name for f in dataclasses.fields(command)]
    assert list(params)[:len(folders) + 1] == folders + ["options"]
    assert params["options"].default is None  # options() then
    assert not {f.name for f in dataclasses.fields(options)} & set(params)
    options()  # every setting has a default
