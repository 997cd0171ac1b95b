"""The view's pieces without a server: the covariance ellipse, the address, the missing SDK."""

from __future__ import annotations

import importlib
import math
import struct
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from roboloc.core.layout import OMNI_3D, PLANAR, StateLayout
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError
from roboloc.frames import estimate_pose
from roboloc.view import FoxgloveView, ServerAddress, ViewFrames, _wire, parse_address
from roboloc.view import _sdk as sdk
from roboloc.view.sink import ELLIPSE_SIGMA, EstimateBatch, _ellipse, xy_covariance


@pytest.mark.parametrize(
    "covariance",
    [
        [[4.0, 0.0], [0.0, 1.0]],
        [[2.0, 0.9], [0.9, 1.0]],
        [[1.0, -0.5], [-0.5, 3.0]],
        [[0.0, 0.0], [0.0, 0.0]],
    ],
)
def test_ellipse_points_lie_on_the_sigma_contour(covariance: list[list[float]]) -> None:
    P = np.array(covariance)
    points = np.array(_ellipse(P, ELLIPSE_SIGMA))
    assert points.shape == (36, 2)
    if not P.any():
        np.testing.assert_allclose(points, 0.0)
        return
    # x^T P^-1 x = sigma^2 on the contour; its extent along each axis is sigma * sqrt(P_ii)
    inverse = np.linalg.inv(P)
    distances = np.einsum("ni,ij,nj->n", points, inverse, points)
    np.testing.assert_allclose(distances, ELLIPSE_SIGMA**2, rtol=1e-9)
    assert points[:, 0].max() <= ELLIPSE_SIGMA * math.sqrt(P[0, 0]) + 1e-9


def test_ellipse_sigma_is_the_95_percent_region() -> None:
    assert math.exp(-(ELLIPSE_SIGMA**2) / 2.0) == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("text", "address"),
    [
        ("8765", ServerAddress("127.0.0.1", 8765)),
        ("0.0.0.0:9000", ServerAddress("0.0.0.0", 9000)),
        ("[::1]:0", ServerAddress("::1", 0)),
    ],
)
def test_parse_address(text: str, address: ServerAddress) -> None:
    assert parse_address(text) == address


@pytest.mark.parametrize("text", ["", "abc", "-1", "65536", ":80", "host:port"])
def test_parse_address_refuses(text: str) -> None:
    with pytest.raises(ConfigError, match=r"'--foxglove' parameter must be \[HOST:\]PORT"):
        parse_address(text)


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.import_module

    def without_foxglove(name: str, package: str | None = None) -> ModuleType:
        if name == "foxglove":
            raise ImportError("No module named 'foxglove'")
        return real(name, package)

    monkeypatch.setattr(importlib, "import_module", without_foxglove)
    with pytest.raises(ConfigError, match=r"pip install 'roboloc\[view\]'"):
        sdk.require_foxglove()


def _estimate(rng: np.random.Generator, layout: StateLayout, stamp: float) -> Gaussian:
    x = rng.normal(size=layout.size)
    root = rng.normal(size=(layout.size, layout.size))
    return Gaussian(stamp, x, root @ root.T, layout)


@pytest.mark.parametrize("layout", [OMNI_3D, PLANAR])
def test_a_batch_reads_each_estimate_as_estimate_pose(layout: StateLayout) -> None:
    rng = np.random.default_rng(21)
    estimates = [_estimate(rng, layout, 10.0 + 0.1 * k) for k in range(5)]
    batch = EstimateBatch.of(estimates)
    assert len(batch) == 5
    for i, estimate in enumerate(estimates):
        pose = estimate_pose(estimate)
        position, q = pose.position.tolist(), pose.q_xyzw.tolist()
        ours = struct.unpack("<BBBdBdBdBBBdBdBdBd", batch.pose(i))
        assert list(ours[3:8:2]) == pytest.approx(position, abs=1e-12)
        assert list(ours[11:18:2]) == pytest.approx(q, abs=1e-12)
        points = np.frombuffer(batch.ellipse(i), dtype=_wire._POINT)
        expected = _ellipse(pose.pose_covariance, ELLIPSE_SIGMA)
        np.testing.assert_allclose(points["x"] - position[0], [p[0] for p in expected], atol=1e-9)
        np.testing.assert_allclose(points["y"] - position[1], [p[1] for p in expected], atol=1e-9)
        np.testing.assert_allclose(points["z"], position[2])
    assert batch.log_times[2] == round(10.2 * 1e9)


def test_a_non_finite_covariance_draws_the_ellipse_at_the_centre() -> None:
    P = np.full((2, 2), np.nan)
    np.testing.assert_allclose(np.array(_ellipse(P, ELLIPSE_SIGMA)), 0.0)


def test_a_view_without_listeners_wants_no_outcomes_and_tallies_them(tmp_path: Path) -> None:
    fg = pytest.importorskip("foxglove")
    frames = ViewFrames(world_frame="odom", base_link_frame="base_link", state_names=("x",))
    context = fg.Context()
    view = FoxgloveView(frames, context=context, topics=["/odom"])
    assert not view.wants_outcomes()
    view.tally({("/odom", "fused"): 3, ("/odom", "rejected"): 1, ("/zupt", "fused"): 2})
    view.tally({("/odom", "fused"): 1})
    assert view.fused == {"/odom": 4, "/zupt": 2}
    assert view.rejected == {"/odom": 1}
    assert "/roboloc/measurements/zupt" in view.topics
    writer = fg.open_mcap(tmp_path / "x.mcap", context=context)
    assert view.wants_outcomes()
    writer.close()


@pytest.mark.parametrize("layout", [OMNI_3D, PLANAR])
def test_the_xy_block_of_a_covariance(layout: StateLayout) -> None:
    P = np.arange(float(layout.size**2)).reshape(layout.size, layout.size)
    ix, iy = layout.index("x"), layout.index("y")
    expected = [[P[ix, ix], P[ix, iy]], [P[iy, ix], P[iy, iy]]]
    np.testing.assert_array_equal(xy_covariance(P, layout), expected)
