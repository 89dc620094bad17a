"""The shared flag helpers: one-line errors, defaults in --help, and --config RUN.toml."""
from __future__ import annotations

import pytest

from quadswarm.cli import Parser, add_config_flag, parse_args_with_config

pytestmark = pytest.mark.fast


def _parser():
    p = Parser(prog="t")
    add_config_flag(p)
    g = p.add_argument_group("formation")
    g.add_argument("--max-speed", type=float, default=0.5, help="m/s")
    g.add_argument("--method", choices=["geometric", "potential"], default="geometric")
    g.add_argument("--quiet", action="store_true")
    g.add_argument("--url", action="append", default=[])
    return p


def test_help_shows_every_default():
    text = _parser().format_help()
    assert "m/s (default: 0.5)" in text and "(default: geometric)" in text


def test_config_file_supplies_flags_and_the_command_line_overrides(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('quiet = true\nurl = ["udpin:127.0.0.1:1", "udpin:127.0.0.1:2"]\n'
                 '[formation]\nmax-speed = 2\nmethod = "potential"\n')
    a = parse_args_with_config(_parser(), ["--config", str(f)])
    assert (a.max_speed, a.method, a.quiet, a.url) == (2.0, "potential", True, ["udpin:127.0.0.1:1", "udpin:127.0.0.1:2"])
    a = parse_args_with_config(_parser(), ["--config", str(f), "--max-speed=1.5", "--url", "udpout:h:3"])
    assert (a.max_speed, a.url) == (1.5, ["udpout:h:3"])


@pytest.mark.parametrize("text, why", [
    ("nonsense = 1\n", "unknown setting 'nonsense'"),
    ("method = \"sideways\"\n", "invalid choice"),
    ("max_speed = \"fast\"\n", "invalid float value"),
    ("quiet = 3\n", "true or false"),
    ("max-speed = [1, 2]\n", "one value"),
    ("[[x]]\n", "unknown setting"),
    ("= broken", "not valid TOML"),
])
def test_a_bad_file_is_one_line_and_exit_2(tmp_path, capsys, text, why):
    f = tmp_path / "run.toml"
    f.write_text(text)
    with pytest.raises(SystemExit) as e:
        parse_args_with_config(_parser(), ["--config", str(f)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and why in err, err


def test_a_missing_file_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        parse_args_with_config(_parser(), ["--config", str(tmp_path / "none.toml")])
    assert e.value.code == 2 and "No such file" in capsys.readouterr().err
