"""The PCE input encoding (numpy only)."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mjx_reorient.batch import encoding
from mjx_reorient.errors import InvalidConfig


def _tcp(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.tile(np.eye(4), (n, 1, 1))
    t[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    t[:, :3, 3] = rng.uniform(-1, 1, (n, 3))
    return t


def test_columns_and_dims():
    a, b = _tcp(5, 0), _tcp(5, 1)
    carry = np.array([True, False, True, False, False])
    ext = np.abs(np.random.default_rng(2).normal(size=(5, 3)))
    for enc, d in (("euler", 16), ("rot6d", 22)):
        x = encoding.encode(a, b, carry, ext, enc)
        assert x.shape == (5, d) == (5, encoding.input_dim(enc)) and x.dtype == np.float32
        assert len(encoding.columns(enc)) == d
        p = encoding.POSE_DIMS[enc]
        np.testing.assert_allclose(x[:, :3], a[:, :3, 3], atol=1e-6)
        np.testing.assert_allclose(x[:, p : p + 3], b[:, :3, 3], atol=1e-6)
        np.testing.assert_array_equal(x[:, 2 * p], carry.astype(np.float32))
        np.testing.assert_allclose(x[:, 2 * p + 1 :], ext, atol=1e-6)
    x = encoding.encode(a, b, carry, ext, "euler")
    back = Rotation.from_euler("xyz", x[:, 3:6]).as_matrix()
    np.testing.assert_allclose(back, a[:, :3, :3], atol=1e-5)
    assert np.all((x[:, 3] >= 0) & (x[:, 3] < 2 * np.pi))
    x6 = encoding.encode(a, b, carry, ext, "rot6d")
    np.testing.assert_allclose(x6[:, 3:6], a[:, :3, 0], atol=1e-6)
    np.testing.assert_allclose(x6[:, 6:9], a[:, :3, 1], atol=1e-6)


def test_euler_is_continuous_for_the_gripper_down():
    """Roll ~ pi (tcp z axis down) must not jump between +pi and -pi under tiny rotations."""
    down = np.tile(np.eye(4), (2, 1, 1))
    down[:, :3, :3] = (
        Rotation.from_rotvec([[1e-6, 0, 0], [-1e-6, 0, 0]]) * Rotation.from_euler("x", np.pi)
    ).as_matrix()
    x = encoding.encode(down, down, np.zeros(2, bool), np.zeros((2, 3)))
    assert np.abs(x[0, 3:6] - x[1, 3:6]).max() < 1e-4


def test_bad_input():
    a = _tcp(3)
    ok = dict(carrying=np.zeros(3, bool), extents=np.zeros((3, 3)))
    with pytest.raises(InvalidConfig, match="valid"):
        encoding.encode(a, a, encoding="quat", **ok)
    with pytest.raises(InvalidConfig, match="4, 4"):
        encoding.encode(a[:, :3], a, **ok)
    with pytest.raises(InvalidConfig, match="poses"):
        encoding.encode(a, a[:2], **ok)
    with pytest.raises(InvalidConfig, match="carrying"):
        encoding.encode(a, a, np.zeros(2, bool), ok["extents"])
    with pytest.raises(InvalidConfig, match="extents"):
        encoding.encode(a, a, ok["carrying"], -np.ones((3, 3)))
    with pytest.raises(InvalidConfig, match="NaN"):
        encoding.encode(a * np.nan, a, **ok)
    assert encoding.encode(a[:0], a[:0], np.zeros(0, bool), np.zeros((0, 3))).shape == (0, 16)


def test_no_jax_import():
    code = "import sys, mjx_reorient.batch.encoding; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
