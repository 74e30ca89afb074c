"""References for tests and benchmarks (needs the ``test`` extra: clarabel, daqp,
scipy): the float64 hierarchy solver and random hierarchies of fixed structure.
Not imported by ``import qpjax``."""
