"""The view's pieces without a server: the covariance ellipse, the address, the missing SDK."""

from __future__ import annotations

import importlib
import math
from types import ModuleType

import numpy as np
import pytest

from roboloc.errors import ConfigError
from roboloc.view import ServerAddress, parse_address
from roboloc.view import _sdk as sdk
from roboloc.view.sink import ELLIPSE_SIGMA, _ellipse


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
