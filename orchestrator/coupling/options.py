"""Coupling settings: the scene's ``[coupling]`` section is the coupling's options.

Every setting is declared once, with its unit, default, valid range and doc, in
:class:`orchestrator.problem.scene.CouplingConfig` (``macfsi keys`` lists them); made
directly, ``CouplingOptions(...)`` checks its fields as a scene file does.
"""

from __future__ import annotations

from orchestrator.problem.scene import CouplingConfig, Scene

#: The coupling settings (one frozen dataclass shared with the scene).
CouplingOptions = CouplingConfig


def coupling_options(scene: Scene) -> CouplingOptions:
    """The coupling settings of a scene's ``[coupling]`` section (every key)."""
    return scene.coupling
