"""Bad arguments raise a colonav exception whose message is the line the
CLI prints for the same mistake (after `error: `) — never a panic or an abort."""

from __future__ import annotations

import numpy as np
import pytest

import colonav
from colonav import ActionError, ColonavError, ConfigError, ResetNeeded

from conftest import REPO


def cli_line(code_err: tuple[int, str]) -> str:
    code, err = code_err
    assert code == 1 or code == 2, (code, err)
    first = err.strip().splitlines()[0]
    assert first.startswith("error: "), err
    return first[len("error: "):]


def one_line(e: BaseException) -> str:
    msg = str(e)
    assert "\n" not in msg and msg, repr(msg)
    assert isinstance(e, ColonavError) and not type(e).__name__.startswith("Panic")
    return msg


def test_unknown_model(cli, tmp_path):
    with pytest.raises(ConfigError) as e:
        colonav.make("c7")
    msg = one_line(e.value)
    assert msg == "unknown colon model `c7`; expected one of c0, c1, c2"
    # clap prefixes the value it rejected; the reason is the domain's same sentence.
    assert cli_line(cli("render", "--model", "c7", "--out", str(tmp_path / "x.png"))).endswith(msg)
    with pytest.raises(ConfigError):
        colonav.make_vec("C9", num_envs=2)


@pytest.mark.parametrize(
    "text",
    ["[camera]\nfov_deg = 200.0\n", "[camera]\nfov = 90.0\n", "[robot]\nsegments = \"many\"\n", "[camera\nwidth = 3\n"],
    ids=["out_of_range", "unknown_field", "wrong_type", "bad_toml"],
)
def test_bad_config_file_gives_the_cli_message(cli, tmp_path, text):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(ConfigError) as e:
        colonav.make("c0", config=cfg)
    msg = one_line(e.value)
    assert msg.startswith(f"{cfg}: "), msg
    assert msg == cli_line(cli("render", "--config", str(cfg), "--out", str(tmp_path / "x.png")))
    with pytest.raises(ConfigError) as e:
        colonav.make_vec(config=cfg, num_envs=2)
    assert str(e.value) == msg


def test_bad_override_names_the_field_as_the_cli_override_does(cli, tmp_path):
    with pytest.raises(ConfigError) as e:
        colonav.make("c0", overrides={"camera": {"width": 0}})
    msg = one_line(e.value)
    assert msg == "overrides: field `camera.width`: = 0 is outside [8, 2048]"
    line = cli_line(cli("render", "--width", "0", "--out", str(tmp_path / "x.png")))
    assert line == "command-line override: field `camera.width`: = 0 is outside [8, 2048]"
    assert msg.split(": ", 1)[1] == line.split(": ", 1)[1]
    with pytest.raises(ConfigError) as e:
        colonav.make("c0", config={"camera": {"fov": 1.0}})
    assert one_line(e.value).startswith("overrides: field `camera")
    assert "unknown field `fov`" in str(e.value)
    with pytest.raises(ConfigError):
        colonav.make("c0", config={"camera": {"width": object()}})
    with pytest.raises(ConfigError):
        colonav.make("c0", config=12)


def test_a_broken_mesh_gives_the_cli_message(cli, tmp_path):
    mesh = tmp_path / "broken.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(ConfigError) as e:
        colonav.make(str(mesh))
    msg = one_line(e.value)
    assert str(mesh) in msg
    assert msg == cli_line(cli("inspect-model", str(mesh), "--png", str(tmp_path / "m.png")))
    cfg = tmp_path / "mesh.toml"
    cfg.write_text(f'[colon.mesh]\npath = "{mesh}"\n')
    with pytest.raises(ConfigError) as e:
        colonav.make(config=cfg)
    assert one_line(e.value) == cli_line(cli("render", "--config", str(cfg), "--out", str(tmp_path / "x.png")))
    with pytest.raises(ConfigError) as e:
        colonav.make(str(tmp_path / "missing.stl"))
    assert "missing.stl" in one_line(e.value)


def test_missing_depth_weights_give_the_cli_message(cli, tmp_path):
    cfg = tmp_path / "net.toml"
    cfg.write_text(f'[nav]\ndepth_source = "model"\ndepth_weights = "{tmp_path}/none.safetensors"\n')
    with pytest.raises(ConfigError) as e:
        colonav.make("c0", config=cfg)
    msg = one_line(e.value)
    assert msg.startswith(f"nav.depth_weights = {tmp_path}/none.safetensors: "), msg
    assert msg == cli_line(cli("train", str(cfg), "--deterministic", "--quiet", "--out", str(tmp_path / "run")))
    cfg.write_text('[nav]\ndepth_source = "model"\n')
    with pytest.raises(ConfigError) as e:
        colonav.make("c0", config=cfg)
    assert "nav.depth_weights" in one_line(e.value)


def test_bad_actions_raise_and_leave_the_env_usable(small):
    env = colonav.make("c0", config=small)
    env.reset(seed=0)
    for bad in (np.zeros(2), np.zeros((2, 3)), [[0.0, 0.0, 0.0, 0.0]]):
        with pytest.raises(ActionError) as e:
            env.step(bad)
        assert "action shape" in one_line(e.value) and "expected (3,)" in str(e.value)
    for k, name in enumerate(("pitch", "yaw", "axial")):
        a = np.zeros(3, np.float32)
        a[k] = np.nan if k != 1 else np.inf
        with pytest.raises(ActionError) as e:
            env.step(a)
        assert f"component {k} ({name}) is not a finite number" in one_line(e.value)
    obs, *_ = env.step(np.zeros(3))  # nothing was stepped by the bad calls
    assert obs in env.observation_space
    envs = colonav.make_vec("c0", num_envs=3, config=small)
    envs.reset(seed=0)
    with pytest.raises(ActionError) as e:
        envs.step(np.zeros((2, 3)))
    assert one_line(e.value) == "action shape (2, 3) does not fit: expected (3, 3) (pitch, yaw, axial per env)"
    a = np.zeros((3, 3), np.float32)
    a[2, 1] = np.nan
    with pytest.raises(ActionError) as e:
        envs.step(a)
    assert one_line(e.value).startswith("action of env 2 = [0, NaN, 0]: component 1 (yaw)")
    with pytest.raises(ValueError):
        envs.step([["a", "b", "c"]] * 3)


def test_argument_errors(small):
    with pytest.raises(ConfigError, match="num_envs"):
        colonav.make_vec("c0", num_envs=0)
    with pytest.raises(ConfigError, match="threads"):
        colonav.make_vec("c0", num_envs=2, threads=0)
    with pytest.raises(ConfigError, match="obs"):
        colonav.make("c0", obs="pixels")
    with pytest.raises(ConfigError, match="render_mode"):
        colonav.make("c0", render_mode="human")
    env = colonav.make("c0", config=small)
    with pytest.raises(ConfigError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ConfigError, match="options"):
        env.reset(options={"start": 3})
    env.reset(seed=1)
    for _ in range(200):
        _, _, term, trunc, _ = env.step(np.array([1.0, 1.0, 1.0]))
        if term or trunc:
            break
    assert term or trunc
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(3))
