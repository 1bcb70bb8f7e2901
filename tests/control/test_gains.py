import pytest

from star_twin.control.gains import DEFAULT_GAINS, load_gains
from star_twin.errors import ConfigError


def test_default_gains_load():
    g = load_gains()
    assert g.Kp_t.shape == (3,) and (g.a_prime < 1).all()
    assert len(g.sha256) == 64


@pytest.mark.parametrize("old,new,match", [
    ("a_prime = 0.5", "a_prime = 1.5", "translation.x.a_prime"),
    ("[attitude.roll]\nKp = 2500.0", "[attitude.roll]\nKp = \"high\"", "attitude.roll.Kp"),
    ("[engage]", "[engage]\nbogus = 1", "engage.bogus: unknown key"),
])
def test_bad_gain_files_name_file_and_key(tmp_path, old, new, match):
    text = DEFAULT_GAINS.read_text()
    assert old in text
    p = tmp_path / "g.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=match) as e:
        load_gains(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
