"""Scene overrides shared by test modules (imported by them; pytest puts tests/ on the path)."""

#: The slice model at its cheapest: draft mesh, trilinear sections, 12 steps over one cycle
#: (a section table in about 3 s, a run from a cached table in well under 1 s).
FAST_SLICE = [
    "numerics.fidelity=slice",
    "numerics.mesh=draft",
    "numerics.steps_per_cycle=12",
    "numerics.cycles=1.0",
    "numerics.tube_element=hex1",
    "numerics.matrix_element=hex1",
]
