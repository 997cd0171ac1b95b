"""Issue 13's config inputs, one test each: every one is a ConfigError, quickly, in little memory.

Each case once crashed a loader with an internal error (ValueError, OverflowError,
RecursionError), hung it, or read a device until memory ran out; see docs/reliability.md.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import (
    FilterConfig,
    load_chain_config,
    load_filter_config,
    load_navsat_file,
    parse_filter_params,
)
from roboloc.config._limits import (
    MAX_COVARIANCE_MAGNITUDE,
    MAX_FILE_BYTES,
    MAX_FREQUENCY,
    MAX_GRAVITY,
    MAX_NESTING_DEPTH,
    MAX_STATE_MAGNITUDE,
    MAX_UKF_ALPHA,
    MAX_UKF_KAPPA_BETA,
    MAX_YAML_NODES,
)
from roboloc.config._yaml import exponent_floats, load_yaml_text, read_text
from roboloc.config.maps import load_landmark_map
from roboloc.config.navsat import is_chain_file
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer

from .._records import NS_PER_S, T0_NS, config, drive, odom_msg, update_vector
from ._budget import within_budget

Loader = Callable[[Path], object]

LOADERS: dict[str, Loader] = {
    "filter": load_filter_config,
    "navsat": lambda path: load_navsat_file(path),
    "chain": load_chain_config,
    "map": load_landmark_map,
}

#: Scalars that match a YAML 1.1 type but that PyYAML's constructors cannot build: each raised a
#: ValueError (or KeyError) out of every loader.
UNBUILDABLE = {
    "._e5": "a number",  # an exponent float whose mantissa is only an underscore
    "0x_": "an integer",  # hexadecimal without digits
    "0b_": "an integer",
    "+0x_": "an integer",
    "2001-13-45": "a timestamp",  # month 13
    "2001-02-30": "a timestamp",  # day 30 of February
    "2001-12-14t21:59:43.10+99:99": "a timestamp",  # an offset beyond a day
    "!!bool x": "a boolean",
    "!!int foo": "an integer",
    "!!timestamp x": "a timestamp",  # an AttributeError: no match to read the fields of
    "1" * 5000: "an integer",  # beyond Python's 4,300-digit conversion limit
}

LAUGHS = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
    f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 10)}]\n" for k in range(8)
)
"""A YAML "billion laughs": 9 lines, 10^9 list entries once every alias is expanded."""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _launch(body: str) -> str:
    return (
        '<launch>\n  <node pkg="robot_localization" type="ekf_localization_node" name="ekf">\n'
        f"{body}\n  </node>\n</launch>\n"
    )


# -- YAML that PyYAML cannot build -------------------------------------------------------------


@pytest.mark.parametrize("loader", sorted(LOADERS))
@pytest.mark.parametrize("scalar", sorted(UNBUILDABLE))
def test_an_unbuildable_scalar_is_a_config_error_in_every_loader(
    tmp_path: Path, loader: str, scalar: str
) -> None:
    path = write(tmp_path, "params.yaml", f"odom0: /odom\nfrequency: {scalar}\n")
    with pytest.raises(ConfigError, match=rf"cannot be read as {UNBUILDABLE[scalar]}.*line 2"):
        LOADERS[loader](path)
    assert is_chain_file(path) is False  # the chain detector never raises


def test_an_exponent_float_of_underscores_stays_a_string_from_a_parameter_server() -> None:
    assert exponent_floats("._e5") == "._e5"
    assert exponent_floats("1_0e-2") == pytest.approx(0.1)


# -- huge integers -----------------------------------------------------------------------------

HUGE = 10**400


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"frequency": HUGE}, "'frequency' parameter must be a finite number"),
        ({"initial_state": [HUGE] + [0] * 14}, r"'initial_state'.*entry 0 is int 1000.*not finite"),
        ({"process_noise_covariance": [HUGE] * 15}, "'process_noise_covariance'.*not finite"),
        ({"odom0": "/o", "odom0_config": [HUGE] * 15}, "entry 0 is the int 1000"),
        ({"alpha": -HUGE}, "'alpha' parameter must be a finite number"),
    ],
)
def test_a_huge_integer_is_a_config_error(params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_filter_params(params)


def test_a_huge_integer_threshold_is_no_gate() -> None:
    config = parse_filter_params({"odom0": "/o", "odom0_pose_rejection_threshold": HUGE})
    assert config.sensors[0].pose_rejection_threshold == math.inf


def test_huge_integers_in_a_file_a_map_and_a_navsat_datum(tmp_path: Path) -> None:
    digits = "9" * 400
    with pytest.raises(ConfigError, match="'frequency' parameter must be a finite number"):
        load_filter_config(write(tmp_path, "a.yaml", f"odom0: /o\nfrequency: {digits}\n"))
    with pytest.raises(ConfigError, match=r"landmark 'b'.*position must be finite\. Got 9999"):
        load_landmark_map(write(tmp_path, "map.yaml", f"b: [{digits}, 0]\n"))
    navsat = f"wait_for_datum: true\ndatum: [{digits}, 0.0, 0.0]\n"
    with pytest.raises(ConfigError, match=r"'datum'.*entry 0 is int 9999.*not finite"):
        load_navsat_file(write(tmp_path, "navsat.yaml", navsat))


# -- alias expansion, recursion and depth ------------------------------------------------------


def test_a_billion_laughs_is_refused_quickly_in_ros1_yaml(tmp_path: Path) -> None:
    assert len(LAUGHS) < 1100
    path = write(tmp_path, "laughs.yaml", "odom0: /odom\n" + LAUGHS)
    error = within_budget(lambda: load_filter_config(path))
    assert isinstance(error, ConfigError)
    assert f"more than {MAX_YAML_NODES} nodes" in str(error)


def test_a_billion_laughs_is_refused_in_rosparam_and_a_chain_file(tmp_path: Path) -> None:
    body = "    <rosparam><![CDATA[\n" + LAUGHS + "    ]]></rosparam>"
    launch = write(tmp_path, "laughs.launch", _launch(body))
    error = within_budget(lambda: load_filter_config(launch))
    assert isinstance(error, ConfigError) and "nodes" in str(error)
    nodes = "ekf: {odom0: /odom}\nnavsat: {datum: [0, 0, 0]}\n"
    chain = write(tmp_path, "chain.yaml", nodes + LAUGHS)
    chain_error = within_budget(lambda: load_chain_config(chain))
    assert isinstance(chain_error, ConfigError) and "nodes" in str(chain_error)
    assert within_budget(lambda: is_chain_file(chain)) is False


def test_aliases_within_the_bound_are_read() -> None:
    text = "a: &a [1.0, 2.0]\nb: *a\nc: *a\n"
    assert load_yaml_text(text, source="t") == {"a": [1.0, 2.0], "b": [1.0, 2.0], "c": [1.0, 2.0]}
    # the bound counts expanded nodes: 1 root + 3 keys + 3 lists of 2 = 13 here
    many = "x: &x [" + ", ".join(["0"] * 999) + "]\n" + "".join(f"k{k}: *x\n" for k in range(60))
    # 1,002 nodes on line 1 and 1,001 (a key and 1,000 by the alias) on each line after it
    line = 2 + (MAX_YAML_NODES - 1002) // 1001
    with pytest.raises(ConfigError, match=f"more than {MAX_YAML_NODES} nodes.*line {line},"):
        load_yaml_text(many, source="many.yaml")


@pytest.mark.parametrize("text", ["a: &a {b: *a}\n", "a: &a [1, *a]\n", "a: &a\n  b:\n    c: *a\n"])
def test_a_recursive_alias_is_a_config_error(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, "self.yaml", text)
    for load in LOADERS.values():
        with pytest.raises(ConfigError, match=r"alias \*a refers to a node that contains it"):
            load(path)


def test_yaml_nested_1000_deep_is_a_config_error(tmp_path: Path) -> None:
    path = write(tmp_path, "deep.yaml", "a: " + "[" * 1000 + "]" * 1000 + "\n")
    for load in LOADERS.values():
        error = within_budget(lambda load=load: load(path))  # type: ignore[misc]
        assert isinstance(error, ConfigError)
        assert f"nests deeper than {MAX_NESTING_DEPTH} levels" in str(error)
    block = "".join(f"{' ' * k}k{k}:\n" for k in range(1000)) + " " * 1000 + "v: 1\n"
    with pytest.raises(ConfigError, match="nests deeper than 64 levels at line 64"):
        load_filter_config(write(tmp_path, "block.yaml", block))


def test_yaml_at_the_depth_bound_is_read() -> None:
    depth = MAX_NESTING_DEPTH - 1  # the mapping holding "a" is the first level
    assert load_yaml_text("a: " + "[" * depth + "]" * depth, source="t") is not None


def test_launch_groups_nested_1000_deep_are_a_config_error(tmp_path: Path) -> None:
    groups = '<group ns="g">' * 1000 + "</group>" * 1000
    path = write(tmp_path, "deep.launch", f"<launch>{groups}</launch>")
    for load in (load_filter_config, load_chain_config, load_navsat_file):
        error = within_budget(lambda load=load: load(path))  # type: ignore[misc]
        assert isinstance(error, ConfigError)
        assert f"nest deeper than {MAX_NESTING_DEPTH} levels (<group>)" in str(error)
    assert is_chain_file(path) is False


def test_args_that_double_are_a_config_error(tmp_path: Path) -> None:
    args = '<arg name="a0" default="xxxxxxxx"/>' + "".join(
        f'<arg name="a{k + 1}" default="$(arg a{k})$(arg a{k})"/>' for k in range(40)
    )
    path = write(tmp_path, "args.launch", f"<launch>{args}</launch>")
    error = within_budget(lambda: load_filter_config(path))
    assert isinstance(error, ConfigError)
    assert "grows to more than" in str(error) and "substitutions" in str(error)


def test_xml_entities_are_refused(tmp_path: Path) -> None:
    laughs = '<!DOCTYPE launch [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
    path = write(tmp_path, "entities.launch", laughs + "<launch>&b;</launch>")
    with pytest.raises(ConfigError, match=r"declares XML entities \(<!ENTITY"):
        load_filter_config(path)


# -- what a file may be ------------------------------------------------------------------------


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_devices_are_refused_everywhere_a_file_is_named(tmp_path: Path, device: str) -> None:
    if not os.path.exists(device):
        pytest.skip(f"{device} does not exist here")
    cases = {
        "rosparam.launch": _launch(f'    <rosparam command="load" file="{device}"/>'),
        "textfile.launch": _launch(f'    <param name="robot_description" textfile="{device}"/>'),
    }
    for name, text in cases.items():
        path = write(tmp_path, name, text)
        error = within_budget(lambda path=path: load_filter_config(path))  # type: ignore[misc]
        assert isinstance(error, ConfigError)
        assert f"'{device}': it is not a regular file" in str(error)
    params = {"range0": "/ranges", "range0_map": device}
    error = within_budget(lambda: parse_filter_params(params))
    assert isinstance(error, ConfigError) and "not a regular file" in str(error)
    for load in LOADERS.values():
        with pytest.raises(ConfigError, match="not a regular file"):
            load(Path(device))


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path: Path) -> None:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no fifos on this system")
    fifo = tmp_path / "params.yaml"
    os.mkfifo(fifo)
    error = within_budget(lambda: read_text(fifo))
    assert isinstance(error, ConfigError)
    assert "not a regular file (a device, fifo or socket)" in str(error)


def test_a_file_above_the_size_bound_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_bytes(b"# " + b"x" * MAX_FILE_BYTES + b"\nodom0: /odom\n")
    with pytest.raises(ConfigError, match=f"larger than {MAX_FILE_BYTES} bytes"):
        load_filter_config(path)
    path.write_bytes(b"# " + b"x" * (MAX_FILE_BYTES - 100) + b"\nodom0: /odom\n")
    assert load_filter_config(path).sensors[0].topic == "/odom"


# -- accepted values: bounded so that the run neither hangs nor overflows ----------------------


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"frequency": 1e9}, f"'frequency' parameter must be at most {MAX_FREQUENCY:g}"),
        ({"filter_type": "ukf", "alpha": 1e300}, "'alpha' parameter must be at most 1"),
        ({"kappa": -1e300}, "'kappa' parameter must be at least -1000"),
        ({"beta": 1e300}, "'beta' parameter must be at most 1000"),
        ({"initial_state": [0.0] * 6 + [1e300] + [0.0] * 8}, r"entry 6 is 1e\+300"),
        ({"initial_estimate_covariance": [1e300] * 15}, "each at most 1e\\+12 in magnitude"),
        ({"process_noise_covariance": [1e150] * 15}, "each at most 1e\\+12 in magnitude"),
        ({"gravitational_acceleration": 1e300}, "must be at most 1000"),
        ({"sensor_timeout": 1e300}, "'sensor_timeout' parameter must be at most 1e\\+09"),
        ({"transform_time_offset": -1e300}, "must be at least -1e\\+09"),
        ({"history_length": 1e300}, "'history_length' parameter must be at most 1e\\+09"),
    ],
)
def test_values_beyond_their_bounds_are_config_errors(
    params: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_filter_params(params)


def test_navsat_values_are_bounded(tmp_path: Path) -> None:
    path = write(tmp_path, "navsat.yaml", "frequency: 1.0e9\nyaw_offset: 0.0\n")
    with pytest.raises(ConfigError, match="'frequency' parameter must be at most 1000"):
        load_navsat_file(path)
    path = write(tmp_path, "navsat.yaml", "delay: 1.0e300\nyaw_offset: 0.0\n")
    with pytest.raises(ConfigError, match="'delay' parameter must be at most 1e\\+09"):
        load_navsat_file(path)


def test_a_landmark_beyond_the_bound_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"landmark 'a'.*at most 1e\+09 m in magnitude"):
        load_landmark_map(write(tmp_path, "map.yaml", "a: [1.0e300, 0.0]\n"))


def _extreme(filter_type: str) -> FilterConfig:
    """Every bounded value at its bound."""
    state = [MAX_STATE_MAGNITUDE] * 15
    params: dict[str, object] = {
        "filter_type": filter_type,
        "frequency": MAX_FREQUENCY,
        "odom0": "/odom",
        "odom0_config": update_vector("x", "y", "yaw", "vx"),
        "initial_state": state,
        "initial_estimate_covariance": [MAX_COVARIANCE_MAGNITUDE] * 15,
        "process_noise_covariance": [MAX_COVARIANCE_MAGNITUDE] * 15,
        "gravitational_acceleration": MAX_GRAVITY,
    }
    if filter_type == "ukf":
        params.update(alpha=MAX_UKF_ALPHA, kappa=MAX_UKF_KAPPA_BETA, beta=MAX_UKF_KAPPA_BETA)
    return config(params)


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_a_config_at_every_bound_runs_and_stays_finite(filter_type: str) -> None:
    localizer = Localizer(_extreme(filter_type))
    step = NS_PER_S // 10
    odometry = [
        ("/odom", odom_msg(T0_NS + k * step, (0.1 * k, 0.0, 0.0), linear=(1.0, 0.0, 0.0)))
        for k in range(10)
    ]
    final = drive(localizer, odometry)
    assert final is not None
    assert np.all(np.isfinite(final.x)) and np.all(np.isfinite(final.P))
    assert final.x[0] == pytest.approx(0.9, abs=1e-3)  # the odometry's x, not the initial 1e9
