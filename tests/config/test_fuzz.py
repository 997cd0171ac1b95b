"""Hypothesis-generated config input: every loader returns a valid config or a ConfigError.

Two kinds of input, for every loader (filter, navsat, chain, landmark map and the chain
detector): random YAML or launch-XML *text* built from the tokens that matter to the readers,
and well-formed files holding the loaders' *real keys* with random values, in each file form
(flat ROS 1, ROS 1 per node, ROS 2, launch XML with ``<param>`` and ``<rosparam>``).  Each load
must finish within 5 s and 500 MB (tests/config/_budget.py).  A config that is returned must
hold its bounds: a frequency within range, finite vectors and matrices within their magnitudes.

``make test`` runs 200 examples a test; ``make fuzz`` 10,000 (tests/config/conftest.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from roboloc.config import (
    ChainConfig,
    FilterConfig,
    NavSatConfig,
    load_chain_config,
    load_filter_config,
    load_navsat_file,
)
from roboloc.config._limits import (
    MAX_COVARIANCE_MAGNITUDE,
    MAX_FREQUENCY,
    MAX_STATE_MAGNITUDE,
    MIN_FREQUENCY,
)
from roboloc.config.maps import LandmarkMap, load_landmark_map
from roboloc.config.navsat import NAVSAT_KEYS, ROBOLOC_NAVSAT_KEYS, is_chain_file
from roboloc.config.schema import (
    CONTROL_KEYS,
    FILTER_KEYS,
    LIVE_ONLY_KEYS,
    SENSOR_KINDS,
    SENSOR_SUFFIXES,
)
from roboloc.errors import ConfigError

from ._budget import within_budget

# -- checks of what a loader returned ---------------------------------------------------------


def _check_filter(config: FilterConfig) -> None:
    assert MIN_FREQUENCY <= config.frequency <= MAX_FREQUENCY
    assert np.all(np.abs(config.initial_state) <= MAX_STATE_MAGNITUDE)
    for matrix in (config.process_noise_covariance, config.initial_estimate_covariance):
        assert np.all(np.abs(matrix) <= MAX_COVARIANCE_MAGNITUDE)
    assert 0.0 < config.alpha <= 1.0
    assert all(math.isfinite(x) for x in (config.kappa, config.beta, config.sensor_timeout))


def _check_navsat(config: NavSatConfig) -> None:
    assert MIN_FREQUENCY <= config.frequency <= MAX_FREQUENCY
    assert math.isfinite(config.delay) and math.isfinite(config.yaw_offset)


def _load_all(path: Path, *, with_map: bool) -> None:
    """Run every loader on ``path``: each returns a valid result or raises ConfigError."""
    result = within_budget(lambda: load_filter_config(path), traced=False)
    if isinstance(result, FilterConfig):
        _check_filter(result)
    else:
        assert isinstance(result, ConfigError)
    navsat = within_budget(lambda: load_navsat_file(path), traced=False)
    if not isinstance(navsat, ConfigError):
        _check_navsat(navsat[0])
    chain = within_budget(lambda: load_chain_config(path), traced=False)
    if isinstance(chain, ChainConfig):
        for config in chain.filters:
            _check_filter(config)
        if chain.navsat is not None:
            _check_navsat(chain.navsat)
    else:
        assert isinstance(chain, ConfigError)
    assert isinstance(within_budget(lambda: is_chain_file(path), traced=False), bool)
    if with_map:
        landmarks = within_budget(lambda: load_landmark_map(path), traced=False)
        if isinstance(landmarks, LandmarkMap):
            for landmark in landmarks.values():
                assert all(abs(x) <= MAX_STATE_MAGNITUDE for x in landmark.position)
        else:
            assert isinstance(landmarks, ConfigError)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder for all examples of a module (hypothesis reruns a test body, not a fixture)."""
    return tmp_path_factory.mktemp("fuzz")


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


# -- random text -------------------------------------------------------------------------------

_YAML_TOKENS = [
    *("a", "b", "odom0", "frequency", "ros__parameters", "datum", "position", "std", "ekf"),
    *(": ", ":", "\n", "\n  ", "\n    ", "- ", "-", "[", "]", "{", "}", ", ", "? ", "#", "'", '"'),
    *("&a ", "&b ", "*a", "*b", "!!int ", "!!float ", "!!bool ", "!!str ", "!!timestamp "),
    *("!!set ", "!!omap ", "!!binary ", "!!python/name:os.system ", "|", ">", "---", "..."),
    *("0", "1", "-1", "30", "1e9", "1e300", "9" * 400, ".inf", ".nan", "0x_", "0b1", "._e5"),
    *("2001-13-45", "2001-12-14", "1:20", "true", "false", "null", "~", "/odom", "\t", "%YAML"),
]
_XML_TOKENS = [
    *("<launch>", "</launch>", '<group ns="g">', "</group>", "<group>", '<group if="false">'),
    '<node pkg="robot_localization" type="ekf_localization_node" name="ekf">',
    '<node pkg="robot_localization" type="navsat_transform_node" name="navsat">',
    *("</node>", '<param name="frequency" value="', '<param name="odom0" value="/odom"/>'),
    *('"/>', '" type="int"/>', '" type="yaml"/>', '<param name="x" textfile="', "<rosparam>"),
    *("</rosparam>", '<rosparam command="load" file="', '<rosparam param="odom0_config">'),
    *('<arg name="a" default="', '"/>', "$(arg a)", "$(arg b)", "$(env HOME)", "$(find x)"),
    *("$(dirname)", "$(eval 1)", "<include file='x'/>", "<!-- c -->", "<![CDATA[", "]]>", "&amp;"),
    *("<!DOCTYPE launch [", '<!ENTITY e "x">', "]>", "&e;", "a: 1", "\n", " ", "1e9", "9" * 400),
    *("[", "]", "{", "}", "/dev/zero", "missing.yaml", "&a [1, *a]", "true", "30"),
]


def _text(size: int) -> st.SearchStrategy[str]:
    """Text that can be written as UTF-8 (no lone surrogates)."""
    return st.text(st.characters(codec="utf-8"), max_size=size)


def _joined(tokens: list[str]) -> st.SearchStrategy[str]:
    pieces = st.sampled_from(tokens) | _text(4)
    return st.lists(pieces, max_size=60).map("".join)


@given(text=_joined(_YAML_TOKENS))
def test_random_yaml_text(folder: Path, text: str) -> None:
    _load_all(_write(folder, "params.yaml", text), with_map=True)


@given(text=_joined(_XML_TOKENS))
def test_random_launch_text(folder: Path, text: str) -> None:
    _load_all(_write(folder, "params.launch", text), with_map=False)


@given(text=_text(200))
def test_arbitrary_text_without_a_suffix(folder: Path, text: str) -> None:
    # no .yaml/.launch suffix: the loaders choose the form by content
    _load_all(_write(folder, "params", text), with_map=True)


# -- real keys with random values --------------------------------------------------------------

_SENSOR_KEYS = [
    f"{kind}{index}{'_' + suffix if suffix else ''}"
    for kind in SENSOR_KINDS
    for index in (0, 1)
    for suffix in ("", *sorted(SENSOR_SUFFIXES[kind]))
]
_KEYS = sorted(
    FILTER_KEYS | CONTROL_KEYS | LIVE_ONLY_KEYS | NAVSAT_KEYS | ROBOLOC_NAVSAT_KEYS
) + sorted(_SENSOR_KEYS)

_NUMBERS = (
    st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats()
    | st.sampled_from([0.0, 1e-9, 1.0, 30.0, 1e9, 1e12, 1e13, 1e300, -1e300, 1e-300])
    | st.sampled_from([10**400, -(10**400), 2**1024, 2**63, -(2**63) - 1])  # beyond float
)
_SCALARS = (
    st.none()
    | st.booleans()
    | _NUMBERS
    | _text(12)
    | st.sampled_from(["/odom", "map", "odom", "base_link", "ekf", "ukf", "19T", "1e-9"])
)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(_text(6), inner, max_size=4),
    max_leaves=10,
) | st.lists(_NUMBERS | st.booleans(), min_size=1, max_size=6).flatmap(
    # vectors of the sizes the loaders expect (3, 6, 15); the full 225-entry covariances are
    # tested in test_schema.py, and their parse time would dominate here
    lambda seed: st.sampled_from([3, 6, 15]).map(lambda n: (seed * n)[:n])
)
_PARAMS = st.dictionaries(st.sampled_from(_KEYS), _VALUES, max_size=8)
_MAP_KEYS = _text(4) | st.integers() | st.booleans()
_MAPS = st.dictionaries(
    _MAP_KEYS,
    _VALUES
    | st.fixed_dictionaries({"position": _VALUES}, optional={"std": _VALUES, "other": _VALUES}),
    max_size=5,
)


def _dump(data: object) -> str:
    return yaml.safe_dump(data, allow_unicode=True, default_flow_style=None, sort_keys=False)


_SHAPES: Mapping[str, Callable[[dict[str, object], dict[str, object]], object]] = {
    "ros1 flat": lambda filter_params, navsat_params: {**navsat_params, **filter_params},
    "ros1 nodes": lambda filter_params, navsat_params: {
        "ekf_se": filter_params,
        "navsat_transform": navsat_params,
    },
    "ros2": lambda filter_params, navsat_params: {
        "robot": {"ekf_node": {"ros__parameters": filter_params}},
        "/**": {"ros__parameters": navsat_params},
    },
}


@given(
    shape=st.sampled_from(sorted(_SHAPES)),
    filter_params=_PARAMS,
    navsat_params=_PARAMS,
    base=st.sampled_from([{}, {"odom0": "/odom", "frequency": 30.0}, {"datum": [0, 0, 0]}]),
)
def test_real_keys_with_random_values_in_yaml(
    folder: Path,
    shape: str,
    filter_params: dict[str, object],
    navsat_params: dict[str, object],
    base: dict[str, object],
) -> None:
    data = _SHAPES[shape]({**base, **filter_params}, navsat_params)
    _load_all(_write(folder, "params.yaml", _dump(data)), with_map=False)


def _param_element(key: str, value: object) -> str:
    if isinstance(value, (list, dict)) or value is None:
        return f"<rosparam param={quoteattr(key)}>{escape(_dump(value))}</rosparam>"
    shown = str(value).lower() if isinstance(value, bool) else str(value)
    return f"<param name={quoteattr(key)} value={quoteattr(shown)}/>"


@given(filter_params=_PARAMS, navsat_params=_PARAMS, as_rosparam=st.booleans())
def test_real_keys_with_random_values_in_launch_xml(
    folder: Path,
    filter_params: dict[str, object],
    navsat_params: dict[str, object],
    as_rosparam: bool,
) -> None:
    def node(kind: str, name: str, params: dict[str, object]) -> str:
        if as_rosparam:
            body = f"<rosparam>{escape(_dump(params))}</rosparam>"
        else:
            body = "".join(_param_element(key, value) for key, value in params.items())
        return f'<node pkg="robot_localization" type="{kind}" name="{name}">{body}</node>'

    text = (
        "<launch>"
        + node("ekf_localization_node", "ekf", {"odom0": "/odom", **filter_params})
        + node("navsat_transform_node", "navsat", navsat_params)
        + "</launch>"
    )
    _load_all(_write(folder, "params.launch", text), with_map=False)


@given(landmarks=_MAPS)
def test_random_landmark_maps(folder: Path, landmarks: dict[object, object]) -> None:
    path = _write(folder, "map.yaml", _dump(landmarks))
    result = within_budget(lambda: load_landmark_map(path), traced=False)
    if isinstance(result, LandmarkMap):
        assert len(result) == len(landmarks)
        for landmark in result.values():
            assert all(math.isfinite(x) and abs(x) <= MAX_STATE_MAGNITUDE for x in landmark.std)
    else:
        assert isinstance(result, ConfigError)
