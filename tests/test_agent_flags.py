"""`quadswarm agent` and `quadswarm spawn` flags: grouped, every default in --help once, --config RUN.toml."""
from __future__ import annotations

import math

import pytest

from quadswarm.cli import parse_args_with_config
from quadswarm.sitl import agent, spawn
from quadswarm.sitl.config import build_parser, config_from_args

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("build, groups, with_defaults", [
    (build_parser, ("identity and network:", "vehicle:", "time:", "neighbour plane (Zenoh):"),
     ("--sysid", "--port", "--base-port", "--bind", "--out", "--start", "--yaw", "--origin", "--speedup",
      "--wake-ms", "--duration", "--clock", "--swarm", "--zenoh-connect")),
    (spawn.build_parser, ("swarm:", "network:", "vehicles:", "time:", "neighbour plane (Zenoh):", "supervision:",
                          "output:"),
     ("--first-sysid", "--layout", "--spacing", "--offset", "--base-port", "--bind", "--out", "--origin", "--speedup", "--wake-ms", "--duration",
      "--clock", "--swarm", "--zenoh-connect", "--router", "--restart-at", "--max-restarts")),
])
def test_help_groups_the_flags_and_shows_each_default_once(build, groups, with_defaults):
    text = build().format_help()
    for g in groups:
        assert f"\n{g}\n" in text, g
    flat = " ".join(text.split())
    for flag in with_defaults:
        entry = flat.split(f" {flag} ", 1)[1].split(" --", 1)[0]
        assert entry.count("(default: ") == 1 and entry.count("default") == 1, (flag, entry)
    assert flat.count("default") == len(with_defaults)


def test_a_run_file_gives_any_flag_and_the_command_line_wins(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('sysid = 3\nout = ["none"]\n[vehicle]\nstart = "1,2,0"\n[time]\nspeedup = "max"\nwake-ms = 20\n')
    cfg = config_from_args(parse_args_with_config(build_parser(), ["--config", str(f), "--sysid", "4"]))
    assert (cfg.sysid, cfg.port, cfg.start_ned, cfg.outs, cfg.wake_ms) == (4, 14563, (1.0, 2.0, 0.0), [], 20.0)
    assert math.isinf(cfg.speedup)
    f.write_text('count = 5\n[swarm]\nlayout = "circle"\n[network]\nbase-port = 15000\nlisten-all = true\n')
    a = parse_args_with_config(spawn.build_parser(), ["--config", str(f), "--count", "7"])
    assert (a.count, a.layout, a.base_port, a.listen_all) == (7, "circle", 15000, True)


@pytest.mark.parametrize("main", [agent.main, spawn.main])
@pytest.mark.parametrize("text, why", [("sysidd = 3\n", "unknown setting 'sysidd'"),
                                       ("[time]\nwake-ms = \"fast\"\n", "invalid float value")])
def test_a_bad_run_file_is_one_line_and_exit_2(tmp_path, capsys, main, text, why):
    f = tmp_path / "run.toml"
    f.write_text(text)
    with pytest.raises(SystemExit) as e:
        main(["--config", str(f), "--count", "2"] if main is spawn.main else ["--config", str(f)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and why in err and "Traceback" not in err, err
