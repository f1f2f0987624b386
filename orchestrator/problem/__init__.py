"""The problem definition: scenes (units, validated keys), cell geometry, meshes, Pi groups.

Everything downstream (models, coupling, workflows, outputs) reads a :class:`Scene`;
nothing here runs a solver.
"""
