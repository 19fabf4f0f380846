"""Codec round trips: every numeric dtype, 0-d, empty and large arrays, nested models."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared import codec
from shared.messages import Belief, LaserScan, Pose, Truth

DTYPES = ["?", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f2", "f4", "f8", "c8", "c16"]


@pytest.mark.parametrize("dtype", DTYPES + [">i4", ">f8", ">u2"])
@pytest.mark.parametrize("shape", [(), (0,), (3,), (2, 3), (0, 4), (2, 1, 3)])
def test_array_round_trip(dtype, shape):
    rng = np.random.default_rng(7)
    a = (rng.integers(0, 100, size=shape) if shape else np.array(rng.integers(0, 100))).astype(dtype)
    b = codec.decode(codec.encode(a))
    assert isinstance(b, np.ndarray)
    assert b.shape == a.shape
    assert b.dtype == a.dtype.newbyteorder("<") or b.dtype == a.dtype
    assert np.array_equal(a, b)
    # read-only (a decoded message is shared by its readers), owned and aligned
    assert not b.flags.writeable and b.flags.owndata and b.flags.aligned
    with pytest.raises(ValueError):
        b[...] = 0


def test_large_array_is_raw_bytes():
    a = np.random.default_rng(1).standard_normal((1000, 1000)).astype(np.float32)
    data = codec.encode(a)
    assert len(data) < a.nbytes + 64          # no JSON-style blow-up
    assert np.array_equal(codec.decode(data), a)


def test_non_contiguous_and_scalars():
    a = np.arange(20, dtype=np.int16).reshape(4, 5)[:, ::2]
    assert np.array_equal(codec.decode(codec.encode(a)), a)
    s = codec.decode(codec.encode(np.float32(2.5)))
    assert isinstance(s, np.float32) and s == 2.5
    assert codec.decode(codec.encode({"n": np.int64(-3)}))["n"] == -3


def test_nan_and_inf_survive():
    a = np.array([np.nan, np.inf, -np.inf, 0.0], dtype=np.float32)
    b = codec.decode(codec.encode(a))
    assert np.isnan(b[0]) and b[1] == np.inf and b[2] == -np.inf


def test_nested_model_round_trip():
    hyp = np.array([[1.0, 2.0, 0.5, 0.7], [1.1, 2.1, 0.4, 0.3]])
    b = Belief(t=3.0, seq=4, source="localize", pose=Pose(x=1, y=2, theta=0.5), mean=Pose(x=1, y=2, theta=0.5),
               cov=np.eye(3) * 0.01, entropy=-3.2, updated_cells=123, hypotheses=hyp)
    back = Belief.model_validate(codec.decode(codec.encode(b)))
    assert back.pose == b.pose and back.seq == 4 and back.source == "localize"
    assert np.array_equal(back.hypotheses, hyp) and back.cov.dtype == np.float64
    assert back.model_dump_json()  # JSON mode turns arrays into lists


def test_model_with_list_of_models():
    from shared.messages import Contact

    t = Truth(t=1.0, pose=Pose(x=0, y=0, theta=0), v=0.1, w=0.0, visitors=np.zeros((2, 2)),
              behaviours=["wander", "block"], stools=np.zeros((0, 2)),
              contacts=[Contact(t=1.0, what="glass", id="g1", speed=0.4, x=1, y=2)])
    back = Truth.model_validate(codec.decode(codec.encode(t)))
    assert back.contacts[0].what == "glass" and back.stools.shape == (0, 2)


def test_schema_coerces_dtype_and_rejects_floats_for_ints():
    s = LaserScan(t=0, ranges=[1, 2, 3], angle_min=0, angle_increment=0.1, range_min=0, range_max=10,
                  odom=Pose(x=0, y=0, theta=0))
    assert s.ranges.dtype == np.float32
    from pydantic import ValidationError

    from shared.messages import RawLaserFrame

    with pytest.raises(ValidationError):
        RawLaserFrame(t=0, device="front", ranges_mm=[1.5, 2.0], start_angle=0, step=0.1, max_range_mm=1)


def test_garbage_raises_codec_error():
    for junk in [b"\xc1", b"\xd4\x07\x00", b"\xc7\x03\x01abc"]:
        with pytest.raises(codec.CodecError):
            codec.decode(junk)
    with pytest.raises(codec.CodecError):
        codec.encode(np.array(["a", "b"]))
    with pytest.raises(codec.CodecError):
        codec.encode(object())


@given(hnp.arrays(dtype=st.sampled_from([np.float32, np.float64, np.int32, np.uint8, np.bool_]),
                  shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
def test_property_round_trip(a):
    b = codec.decode(codec.encode(a))
    assert b.shape == a.shape and b.dtype == a.dtype
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
