"""The companion configuration: example files, defaults, every class of error, the reference."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from companion.assembly import load_scenario, start_pose, target_tag_ids
from companion.config import (
    CompanionConfig,
    ConfigError,
    config_reference_markdown,
    dump_config,
    load_config,
)
from companion.config.sections import SECTIONS

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "deploy" / "config"
SCENARIO_ONE = ROOT / "scenarios" / "scenario_one.toml"


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("i", [0, 1, 2])
def test_sim_examples_load(i: int) -> None:
    cfg = load_config(CONFIGS / f"sim-uav{i}.toml")
    assert cfg.uav.index == i and cfg.uav.sysid == i + 1 and cfg.uav.name == f"uav{i}"
    assert cfg.autopilot.url == f"udpin://127.0.0.1:{14540 + i}"
    assert cfg.camera.source == "sim" and cfg.camera.port == 5600 + i
    assert cfg.scenario.path == SCENARIO_ONE.resolve()
    assert cfg.scenario.start_index == i
    scenario = load_scenario(cfg)
    start = start_pose(cfg, scenario)
    assert (start.x_m, start.y_m, start.z_m) == pytest.approx([(-3.5, -1.0, 0.2), (0.0, -1.0, 0.2),
                                                                (3.5, -1.0, 0.2)][i])
    assert target_tag_ids(cfg, scenario) == (1, 2)


def test_board_example_loads() -> None:
    cfg = load_config(CONFIGS / "board.toml")
    assert cfg.autopilot.url.startswith("serial:///dev/")
    assert cfg.camera.source == "device" and cfg.camera.device == 0
    assert cfg.log.dir == Path("/var/lib/uav-search/logs")  # the unit's StateDirectory
    assert cfg.clock.mode == "realtime"
    assert cfg.mesh.enabled and cfg.mesh.key_file == CONFIGS / "mesh.key" and cfg.planner.policy == "abt"


def test_defaults_are_the_papers(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, ""))
    m, loc = cfg.mission, cfg.localisation
    assert (m.t_f_s, m.t_max_s, m.hover_init_s) == (1.0, 600.0, 5.0)
    assert (m.v_x_m_s, m.v_y_m_s, m.v_z_m_s, m.v_psi_deg_s) == (0.8, 0.4, 0.5, 30.0)
    assert m.d_c_m == (0.3, 0.3, 0.3)
    assert (loc.initial_sigma_m, loc.odom_drift_sigma_m, loc.odom_drift_yaw_sigma_deg) == (0.5, 0.2, 5.0)
    assert loc.ranger_max_m == 4.0
    assert cfg.planner.share_confidence == 0.9
    assert cfg.autopilot.mavsdk_compid == 196 and cfg.autopilot.setpoint_stream_lead_s == 1.0
    assert cfg.log.flush_s == 1.0 and cfg.log.camera_jpeg_hz == 1.0
    # derived defaults
    assert cfg.uav.sysid == 1 and cfg.camera.port == 5600 and cfg.mesh.port == 15000
    assert cfg.planner.time_budget_s == pytest.approx(0.5)  # the 0.5 s at t_f = 1 s
    assert cfg.scenario.path == (tmp_path / "scenario.toml").resolve()
    assert CompanionConfig().uav.sysid == 1


def test_derived_defaults_follow_index(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[uav]\nindex = 2\n"))
    assert (cfg.uav.sysid, cfg.uav.name, cfg.camera.port, cfg.mesh.port, cfg.scenario.start_index) == (
        3, "uav2", 5602, 15002, 2)


def test_relative_scenario_path_and_overrides(tmp_path: Path) -> None:
    sub = tmp_path / "cfg"
    sub.mkdir()
    (tmp_path / "map.toml").write_text(SCENARIO_ONE.read_text())
    text = '[scenario]\npath = "../map.toml"\nstart_x_m = 1.25\nstart_yaw_deg = 0.0\n[uav]\nindex = 1\n'
    cfg = load_config(write(sub, text))
    assert cfg.scenario.path == (tmp_path / "map.toml").resolve()
    start = start_pose(cfg, load_scenario(cfg))
    assert (start.x_m, start.y_m, start.yaw_rad) == pytest.approx((1.25, -1.0, 0.0))


def test_types_convert(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, '[mission]\nt_max_s = 300\ntarget_tag_ids = [4, 7]\n'
                                      '[camera]\ndevice = "rtsp://cam.local/stream"\n'
                                      '[mesh]\npeers = ["10.0.0.2:15000", "uav2.local:15002"]\n'))
    assert isinstance(cfg.mission.t_max_s, float) and cfg.mission.t_max_s == 300.0
    assert cfg.mission.target_tag_ids == (4, 7)
    assert cfg.camera.device == "rtsp://cam.local/stream"
    assert cfg.mesh.peers == ("10.0.0.2:15000", "uav2.local:15002")


@pytest.mark.parametrize(
    ("text", "key", "value", "problem"),
    [
        # unknown key, unknown section
        ("[mission]\nt_f = 1.0\n", "mission.t_f", "1.0", "unknown key"),
        ("[misson]\nt_f_s = 1.0\n", "misson", "t_f_s", "unknown section"),
        ("verbose = true\n", "verbose", "True", "unknown section"),
        # bad type
        ('[mission]\nt_f_s = "fast"\n', "mission.t_f_s", "'fast'", "must be float"),
        ("[mission]\nseed = 1.5\n", "mission.seed", "1.5", "must be int"),
        ("[mesh]\nenabled = 1\n", "mesh.enabled", "1", "must be bool"),
        ("[uav]\nindex = true\n", "uav.index", "True", "must be int"),
        ('[mission]\nd_c_m = [0.3, "x", 0.3]\n', "mission.d_c_m", "[0.3, 'x', 0.3]", "must be list[float]"),
        ("[mission]\ntarget_tag_ids = 3\n", "mission.target_tag_ids", "3", "must be list[int]"),
        ("[mission]\nt_max_s = " + "9" * 401 + "\n", "mission.t_max_s", "9" * 401, "must be a finite float"),
        ("[mission]\nt_max_s = nan\n", "mission.t_max_s", "nan", "must be a finite float"),
        # out of range
        ("[mission]\nt_f_s = -1.0\n", "mission.t_f_s", "-1.0", "must be > 0"),
        ("[uav]\nindex = -1\n", "uav.index", "-1", "must be >= 0"),
        ("[planner]\ndiscount = 1.0\n", "planner.discount", "1.0", "must be < 1.0"),
        ("[mission]\nd_c_m = [0.3, -0.1, 0.3]\n", "mission.d_c_m[1]", "-0.1", "must be > 0"),
        ("[mission]\nd_c_m = [0.3, 0.3]\n", "mission.d_c_m", "[0.3, 0.3]", "exactly 3"),
        ("[mission]\ntarget_tag_ids = [1, 900]\n", "mission.target_tag_ids[1]", "900", "must be <= 586"),
        ("[camera]\nport = 70000\n", "camera.port", "70000", "must be <= 65535"),
        ("[log]\nflush_s = 5.0\n", "log.flush_s", "5.0", "must be <= 1.0"),
        ("[uav]\nindex = 3\n", "uav.index", "3", "must be < mesh.team_size = 3"),
        ("[mission]\nsearch_altitude_m = 2.8\n", "mission.search_altitude_m", "2.8", "within"),
        ("[mission]\nt_f_s = 0.5\n[planner]\ntime_budget_s = 0.6\n", "planner.time_budget_s", "0.6", "< mission.t_f_s"),
        # bad enum
        ('[clock]\nmode = "fast"\n', "clock.mode", "'fast'", "must be one of ['auto', 'realtime', 'lockstep']"),
        ('[planner]\npolicy = "greedy"\n', "planner.policy", "'greedy'", "must be one of"),
        ('[camera]\nsource = "usb"\n', "camera.source", "'usb'", "must be one of"),
        ('[autopilot]\non_link_loss = "land"\n', "autopilot.on_link_loss", "'land'", "must be one of"),
        # bad formats
        ('[autopilot]\nurl = "udp:14540"\n', "autopilot.url", "'udp:14540'", "MAVSDK connection URL"),
        ('[autopilot]\nurl = "serial://ttyAMA0"\n', "autopilot.url", "'serial://ttyAMA0'", "serial://<device>:<baud>"),
        ('[mesh]\npeers = ["10.0.0.2"]\n', "mesh.peers[0]", "'10.0.0.2'", "host:port"),
        ("[mesh]\nenabled = true\n", "mesh.key_file", "None", "required when mesh.enabled"),
        ('[uav]\nname = "uav 0"\n', "uav.name", "'uav 0'", "letters, digits"),
        ('[scenario]\npath = "~no-such-user/x"\n', "scenario.path", "'~no-such-user/x'", "no such user"),
        ('[mesh]\nkey_file = "~no-such-user/k"\n', "mesh.key_file", "'~no-such-user/k'", "no such user"),
    ],
)
def test_errors_name_file_key_value(tmp_path: Path, text: str, key: str, value: str, problem: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    msg = str(err)
    assert msg.startswith(f"{path}: {key} = ")
    assert value in msg and problem in msg
    assert err.key == key and err.source == str(path)
    assert isinstance(err, ValueError)


def test_error_message_shape(tmp_path: Path) -> None:
    path = write(tmp_path, "[mission]\nt_f_s = -1.0\n", "sim-uav0.toml")
    with pytest.raises(ConfigError, match=r"sim-uav0\.toml: mission\.t_f_s = -1\.0: must be > 0"):
        load_config(path)


def test_unparsable_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[mission\n"))
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")
    cfg = load_config(write(tmp_path, '[scenario]\npath = "missing.toml"\n'))
    with pytest.raises(ConfigError, match=r"scenario\.path"):
        load_scenario(cfg)


@pytest.mark.parametrize(("content", "problem"), [
    (None, "a folder, not a configuration file"),
    (b'[uav]\nname = "\xff"\n', "not valid TOML: not UTF-8"),
    (b"[mission]\nseed = " + b"1" * 5000 + b"\n", "not valid TOML: Exceeds the limit"),
], ids=["folder", "not UTF-8", "5000 digits"])
def test_unreadable_files_name_the_file(tmp_path: Path, content: bytes | None, problem: str) -> None:
    path = tmp_path / "c.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: <file> = {str(path)!r}: ") and problem in str(info.value)


def test_log_dir_must_be_a_folder(tmp_path: Path) -> None:
    afile = write(tmp_path, "", "afile")
    for value, problem in ((afile, "a file, not a folder"), (afile / "sub", f"{afile} is a file, not a folder")):
        with pytest.raises(ConfigError, match=f"log.dir = '{value}': {problem}"):
            load_config(write(tmp_path, f'[log]\ndir = "{value}"\n'))
    assert load_config(write(tmp_path, f'[log]\ndir = "{tmp_path / "new" / "logs"}"\n')).log.dir.parent.name == "new"
    mcap = write(tmp_path, "", "flight.mcap")  # log.dir naming the log file itself
    assert load_config(write(tmp_path, f'[log]\ndir = "{mcap}"\n')).log.dir == mcap
    with pytest.raises(ConfigError, match=f"{afile} is a file, not a folder"):
        load_config(write(tmp_path, f'[log]\ndir = "{afile / "flight.mcap"}"\n'))


def test_with_overrides(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "sim-uav0.toml")
    other = cfg.with_overrides({"mission.t_f_s": 0.5}, uav__index=1)
    assert other.mission.t_f_s == 0.5 and other.planner.time_budget_s == pytest.approx(0.25)
    assert other.uav.sysid == 2 and other.scenario.start_index == 1
    assert other.camera.port == 5600  # set explicitly in the file: kept
    assert other.scenario.path == cfg.scenario.path
    assert cfg.mission.t_f_s == 1.0  # the original is unchanged (frozen)
    with pytest.raises(ConfigError, match=r"<overrides>: mission\.t_f_s = 0: must be > 0"):
        cfg.with_overrides(mission__t_f_s=0)
    with pytest.raises(ConfigError, match="unknown key"):
        cfg.with_overrides(mission__nope=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.mission.t_f_s = 2.0  # type: ignore[misc]


def test_to_dict_and_flat() -> None:
    cfg = load_config(CONFIGS / "sim-uav1.toml")
    d = cfg.to_dict()
    assert set(d) == set(SECTIONS)
    assert d["mission"]["d_c_m"] == [0.3, 0.3, 0.3] and d["scenario"]["path"] == str(SCENARIO_ONE.resolve())
    flat = cfg.flat()
    assert flat["uav.index"] == "1" and flat["autopilot.url"] == "udpin://127.0.0.1:14541"
    assert flat["mission.target_tag_ids"] == ""
    assert all(isinstance(v, str) for v in flat.values())
    assert len(flat) == sum(len(dataclasses.fields(c)) for c in SECTIONS.values())


def test_reference_mentions_every_key() -> None:
    md = config_reference_markdown()
    for name, cls in SECTIONS.items():
        assert f"## [{name}]" in md
        for f in dataclasses.fields(cls):
            row = next(line for line in md.splitlines() if line.startswith(f"| `{name}.{f.name}` |"))
            assert row.count("|") >= 6, row
            assert f.metadata["doc"].split(",")[0].replace("|", "\\|") in row
    assert "| `mission.t_f_s` | float | 1.0 |" in md
    assert "uav.index + 1" in md


def test_every_field_has_a_unit_or_is_dimensionless() -> None:
    units = ("_s", "_m", "_deg", "_hz", "_px", "_gb", "_m_s", "_deg_s", "_m_s2")
    dimensionless = {"index", "sysid", "name", "path", "start_index", "url", "mavsdk_compid", "on_link_loss",
                     "offboard_retry_max", "mode", "target_tag_ids", "seed", "gate_sigma", "source", "host", "port",
                     "device", "policy", "reward_option", "strategy", "episodes_per_step", "discount", "ucb_c",
                     "max_depth", "share_confidence", "enabled", "team_size", "peers", "key_file", "dir", "keep_n",
                     "level", "mission_id", "method", "particles", "result_file", "ranger_fan_rays"}
    for cls in SECTIONS.values():
        for f in dataclasses.fields(cls):
            assert f.name in dimensionless or f.name.endswith(units), f.name


def test_config_does_not_import_the_harness() -> None:
    code = ("import sys, companion.config, companion.flightlog; "
            "print(any(m.startswith('sitl_harness') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


def test_start_yaw_override_degrees(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, f'[scenario]\npath = "{SCENARIO_ONE}"\nstart_yaw_deg = 45.0\n'))
    assert start_pose(cfg, load_scenario(cfg)).yaw_rad == pytest.approx(math.pi / 4)


def test_a_whole_configuration_written_by_dump_config_loads_back_equal(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "sim-uav1.toml").with_overrides({"mission.t_max_s": 100 / 3, "mesh.peers": ["a:1"],
                                                                  "mesh.mission_id": 'q"\\\t\x7fé😀\n'})
    loaded = load_config(write(tmp_path, dump_config(cfg.to_dict())))
    assert loaded.to_dict() == cfg.to_dict()  # every key, floats to the last bit, the odd string too


def test_dump_config_writes_only_the_keys_given_and_loads_them_as_a_file_would(tmp_path: Path) -> None:
    text = dump_config({"mesh": {"team_size": 2, "key_file": None}, "uav": {"index": 1}})
    assert text == "[uav]\nindex = 1\n\n[mesh]\nteam_size = 2\n"  # the dataclasses' order; None: the default
    cfg = load_config(write(tmp_path, text))
    assert (cfg.uav.index, cfg.uav.sysid, cfg.mesh.team_size, cfg.mesh.port) == (1, 2, 2, 15001)


@pytest.mark.parametrize(("sections", "message"), [
    ({"uav": {"indx": 1}}, "<dump>: uav.indx = 1: unknown key (known: index, sysid, name)"),
    ({"uavs": {}}, "<dump>: uavs = {}: unknown section"),
    ({"mission": {"t_f_s": -1.0}}, "<dump>: mission.t_f_s = -1.0: must be > 0"),
    ({"mission": {"t_f_s": math.inf}}, "<dump>: mission.t_f_s = inf: must be a finite float"),
    ({"mission": {"t_f_s": None}}, "<dump>: mission.t_f_s = None: TOML has no null, and the default is 1.0"),
    ({"uav": {"index": 3}, "mesh": {"team_size": 3}}, "<dump>: uav.index = 3: must be < mesh.team_size = 3"),
])
def test_dump_config_refuses_what_load_config_would(sections: dict, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        dump_config(sections)
    assert str(err.value).startswith(message)
