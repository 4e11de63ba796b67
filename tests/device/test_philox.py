"""Philox4x32-10 against the Random123 known-answer vectors, at every lane count the
kernels build with (1, 2, 4, 8, 16) and both precisions, and the draw layout."""
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl.model.plan import uniforms_per_path
from fpi_cl.reference.philox import DrawStream, philox4x32_10
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.probes import Probe

# Random123 tests/kat_vectors, the philox4x32 10-round lines: counter words, key words,
# expected output words. Kept here so a clone tests without ../shared; where the shared
# data sits beside the clone, the test below checks these against it.
KAT = [
    ((0x00000000, 0x00000000, 0x00000000, 0x00000000), (0x00000000, 0x00000000),
     (0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8)),
    ((0xffffffff, 0xffffffff, 0xffffffff, 0xffffffff), (0xffffffff, 0xffffffff),
     (0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd)),
    ((0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344), (0xa4093822, 0x299f31d0),
     (0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1)),
]
KAT_FILE = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "philox_kat.txt"

LANES = (1, 2, 4, 8, 16)
PRECISIONS = ("float", "double")


def shared_kat_lines():
    """The philox4x32 10-round lines of shared/data/philox_kat.txt as KAT tuples."""
    out = []
    for line in KAT_FILE.read_text().splitlines():
        words = line.split()
        if words[:2] == ["philox4x32", "10"]:
            w = tuple(int(x, 16) for x in words[2:])
            out.append((w[0:4], w[4:6], w[6:10]))
    return out


@pytest.mark.skipif(not KAT_FILE.is_file(), reason="no shared/data/philox_kat.txt beside the clone")
def test_vectors_are_the_shared_known_answers():
    assert shared_kat_lines() == KAT


def test_reference_philox_matches_known_answers():
    for ctr, key, expected in KAT:
        out = philox4x32_10(np.array(ctr, dtype=np.uint32)[:, None], np.array(key, dtype=np.uint32))
        assert tuple(int(w) for w in out[:, 0]) == expected


@pytest.fixture(scope="module", params=[(lanes, p) for p in PRECISIONS for lanes in LANES],
                ids=lambda lp: f"lanes{lp[0]}-{lp[1]}")
def probe(request, device):
    """The generation build at a forced lane count: 1 is Random123's philox4x32_R, the
    others the vectorised rounds of philox.clh."""
    lanes, precision = request.param
    if precision == "double" and not device.has_double:
        pytest.skip("device has no double precision")
    cfg = make_config(segments=18, weight="unit", precision=precision)
    probe = Probe(GenerationSolver(cfg, device, lanes=lanes), first_bc(cfg))
    assert probe.solver.lanes == lanes
    return probe


@pytest.mark.opencl
def test_kernel_philox_matches_known_answers(probe):
    """Lane 0 of every work-item is the counter as given (lanes add their index to word 0),
    so the rounds face the known answers directly; the other lanes must agree with the
    reference for their counters."""
    lanes = probe.solver.lanes
    for ctr, key, expected in KAT:
        out = probe.philox_blocks(np.array([ctr], dtype=np.uint32), *key)
        assert out.shape == (lanes, 4)
        assert tuple(int(w) for w in out[0]) == expected
        words = np.array(ctr, dtype=np.uint64)[:, None].repeat(lanes, axis=1)
        words[0] = (words[0] + np.arange(lanes, dtype=np.uint64)) & 0xFFFFFFFF
        ref = philox4x32_10(words.astype(np.uint32), np.array(key, dtype=np.uint32))
        assert np.array_equal(out, ref.T)


@pytest.mark.opencl
def test_path_uniforms_follow_the_counter_layout(probe):
    """Every path draws the same uniforms on the device as in the reference, in (0, 1],
    whatever the lane count."""
    precision = probe.solver.config.precision
    count = uniforms_per_path(16)
    seed = (123 << 32) | 456           # both key words matter
    first = (1 << 32) - 32             # path indices cross the counter's low-word boundary
    got = probe.uniforms(first, 64, count, seed)
    stream = DrawStream(np.arange(first, first + 64, dtype=np.uint64), seed, 0, precision)
    want = np.stack([stream.next() for _ in range(count)], axis=1)
    assert np.array_equal(got.astype(np.float64), want)
    assert got.min() > 0.0 and got.max() <= 1.0


def test_float_uniforms_are_the_leading_bits_of_double_ones():
    paths = np.arange(1000, dtype=np.uint64)
    f, d = DrawStream(paths, 9, 0, "float"), DrawStream(paths, 9, 0, "double")
    for _ in range(12):
        uf, ud = f.next(), d.next()
        assert np.all((uf >= ud) & (uf - ud <= 2.0 ** -24))
