"""ecpid.sim.seeds: one stable, independent stream per named component of a run."""

from ecpid.sim.seeds import derive_seed


def test_derived_seeds_are_stable_32_bit_and_distinct():
    seeds = {derive_seed(s, *names) for s in (0, 1, 2**40, 2**63 - 1)
             for names in ((), ("noise",), ("controller", "pid", "pan"), ("controller", "pid", "tilt"))}
    assert len(seeds) == 16 and all(0 <= s < 2**32 for s in seeds)
    assert derive_seed(3, "target") == derive_seed(3, "target")
    # The high word of a 64-bit seed counts too; names are not concatenated.
    assert derive_seed(2**32, "x") != derive_seed(0, "x")
    assert derive_seed(0, "ab", "c") != derive_seed(0, "a", "bc")
