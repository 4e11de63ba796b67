"""Philox4x32-10 against the Random123 known-answer vectors, and the draw layout."""
import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl.model.plan import uniforms_per_path
from fpi_cl.reference.philox import DrawStream, philox4x32_10
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.probes import Probe

# Random123 tests/kat_vectors, the philox4x32 10-round lines (also in
# shared/data/philox_kat.txt): counter words, key words, expected output words.
KAT = [
    ((0x00000000, 0x00000000, 0x00000000, 0x00000000), (0x00000000, 0x00000000),
     (0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8)),
    ((0xffffffff, 0xffffffff, 0xffffffff, 0xffffffff), (0xffffffff, 0xffffffff),
     (0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd)),
    ((0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344), (0xa4093822, 0x299f31d0),
     (0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1)),
]


def test_reference_philox_matches_known_answers():
    for ctr, key, expected in KAT:
        out = philox4x32_10(np.array(ctr, dtype=np.uint32)[:, None], np.array(key, dtype=np.uint32))
        assert tuple(int(w) for w in out[:, 0]) == expected


@pytest.mark.parametrize("precision", ["float", "double"])
def test_kernel_philox_matches_known_answers(device, precision):
    """Lane 0 of every work-item is the counter as given (lanes add their index to word 0),
    so the vectorised rounds face the known answers directly; the other lanes must agree
    with the reference for their counters."""
    cfg = make_config(segments=6, weight="unit", precision=precision)
    probe = Probe(GenerationSolver(cfg, device), first_bc(cfg))
    lanes = probe.solver.lanes
    for ctr, key, expected in KAT:
        out = probe.philox_blocks(np.array([ctr], dtype=np.uint32), *key)
        assert tuple(int(w) for w in out[0]) == expected
        words = np.array(ctr, dtype=np.uint64)[:, None].repeat(lanes, axis=1)
        words[0] = (words[0] + np.arange(lanes, dtype=np.uint64)) & 0xFFFFFFFF
        ref = philox4x32_10(words.astype(np.uint32), np.array(key, dtype=np.uint32))
        assert np.array_equal(out, ref.T)


@pytest.mark.parametrize("precision", ["float", "double"])
def test_path_uniforms_follow_the_counter_layout(device, precision):
    """Every path draws the same uniforms on the device as in the reference, in (0, 1]."""
    cfg = make_config(segments=18, weight="unit", precision=precision)
    probe = Probe(GenerationSolver(cfg, device), first_bc(cfg))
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
