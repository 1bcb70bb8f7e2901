"""Plant parameter files: the Fossen terms are range-checked data (star_twin/twin/params.py)."""
import numpy as np
import pytest

from star_twin.core.errors import ConfigError
from star_twin.twin.params import PLANTS, PlantParams, load_overrides

SPD = np.diag([125.0, 257.0, 207.0, 0.3, 1.8, 3.6]) + 10.0 * (np.eye(6, k=4) + np.eye(6, k=-4))


def _toml(rows) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{v:g}" for v in r) + "]" for r in rows) + "]"


def test_new_terms_round_trip_through_an_override_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(f"[twin]\nadded_mass_matrix = {_toml(SPD)}\ndrag_quadratic_diag = [1, 2, 3, 4, 5, 6]\n"
                 "current_fixed_mps = [0.1, 0.0, -0.05]\n")
    p = load_overrides(f)
    np.testing.assert_array_equal(p.added_mass(), SPD)
    assert p.drag_quadratic_diag == (1, 2, 3, 4, 5, 6) and p.current_fixed_mps == (0.1, 0.0, -0.05)
    assert p.has_hydro() and not load_overrides(PLANTS / "drag_dominated.toml").has_hydro()
    np.testing.assert_allclose(p.inertia_diag()[:3], p.mass_kg + SPD.diagonal()[:3])


@pytest.mark.parametrize("line, field, why", [
    (f"added_mass_matrix = {_toml(SPD + np.eye(6, k=1))}", "added_mass_matrix", "symmetric"),
    (f"added_mass_matrix = {_toml(SPD - 300 * np.eye(6))}", "added_mass_matrix", "positive definite"),
    ("added_mass_diag = [1, 2, 3, 4, 5, -6]", "added_mass_diag", ""),
    ("drag_quadratic_diag = [1, 2, 3]", "drag_quadratic_diag", ""),
    ("current_fixed_mps = [0, 0, 9]", "current_fixed_mps", ""),
])
def test_bad_fossen_terms_are_one_line_errors_naming_the_field(tmp_path, line, field, why):
    f = tmp_path / "bad.toml"
    f.write_text(f"[twin]\n{line}\n")
    with pytest.raises(ConfigError) as e:
        load_overrides(f)
    msg = str(e.value)
    assert "\n" not in msg and field in msg and str(f) in msg and why in msg


def test_defaults_are_a_still_pool_with_the_physical_terms_on():
    p = PlantParams()
    assert p.has_hydro() and not any(p.residual_force_fixed_n) and not any(p.current_fixed_mps)
