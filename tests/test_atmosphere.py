"""US-1976 atmosphere against published table values and the independent test vectors."""

from __future__ import annotations

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.errors import EnvelopeError

# U.S. Standard Atmosphere 1976, Table I (geometric altitude): kinetic temperature (K), pressure (Pa),
# density (kg/m^3). Values as printed to their 5-6 significant figures.
US76_TABLE = [
    (0.0, 288.150, 101_325.0, 1.2250),
    (5_000.0, 255.676, 54_048.3, 0.73643),
    (11_000.0, 216.774, 22_699.9, 0.36480),
    (20_000.0, 216.650, 5_529.3, 0.088910),
    (30_000.0, 226.509, 1_197.0, 0.018410),
    (50_000.0, 270.650, 79.779, 1.0269e-3),
    (70_000.0, 219.585, 5.2209, 8.2829e-5),
    (80_000.0, 198.639, 1.0524, 1.8458e-5),
    (86_000.0, 186.8673, 0.37338, 6.958e-6),
]


@pytest.mark.parametrize("h, T, p, rho", US76_TABLE)
def test_us76_table(h: float, T: float, p: float, rho: float) -> None:
    a = H.atmosphere(torch.tensor(h, dtype=torch.float64))
    assert a["temperature"].item() == pytest.approx(T, rel=2e-5)
    assert a["pressure"].item() == pytest.approx(p, rel=1e-4)
    assert a["density"].item() == pytest.approx(rho, rel=2e-4)


def test_test_vectors() -> None:
    # docs/sources/test_vectors.md, computed independently.
    a = H.atmosphere(torch.tensor([33_528.0, 47_000.0], dtype=torch.float64))
    assert a["density"].tolist() == pytest.approx([1.064747e-02, 1.496520e-03], rel=1e-6)
    assert a["speed_of_sound"].tolist() == pytest.approx([305.6305, 329.2098], rel=1e-6)
    assert a["temperature"].tolist() == pytest.approx([232.436, 269.684], rel=1e-6)
    assert a["pressure"].tolist() == pytest.approx([710.414, 115.8511], rel=1e-6)


def test_sea_level_speed_of_sound() -> None:
    assert H.atmosphere(0.0)["speed_of_sound"].item() == pytest.approx(340.294, rel=1e-6)


def test_any_shape_and_dtype() -> None:
    h = torch.linspace(0.0, 80_000.0, 24, dtype=torch.float32).reshape(2, 3, 4)
    a32 = H.atmosphere(h)
    a64 = H.atmosphere(h.double())
    for k in ("density", "temperature", "pressure", "speed_of_sound"):
        assert a32[k].shape == (2, 3, 4) and a32[k].dtype == torch.float32
        torch.testing.assert_close(a32[k].double(), a64[k], rtol=1e-5, atol=0.0)


def test_continuous_across_layer_boundaries() -> None:
    for hb in (11_000.0, 20_000.0, 32_000.0, 47_000.0, 51_000.0, 71_000.0):
        zb = hb * 6_356_766.0 / (6_356_766.0 - hb)  # geometric altitude of the geopotential boundary
        a = H.atmosphere(torch.tensor([zb - 1e-3, zb + 1e-3], dtype=torch.float64))
        for k in ("density", "pressure", "temperature"):
            assert a[k][0].item() == pytest.approx(a[k][1].item(), rel=1e-6)


def test_density_decreases_monotonically() -> None:
    rho = H.atmosphere(torch.linspace(-5_000.0, 86_000.0, 2001, dtype=torch.float64))["density"]
    assert bool((rho[1:] < rho[:-1]).all())


@pytest.mark.parametrize("h", [-6_000.0, 90_000.0, float("nan")])
def test_out_of_range_raises(h: float) -> None:
    with pytest.raises(EnvelopeError, match="altitude"):
        H.atmosphere(torch.tensor([1000.0, h]))
