"""Up-front feasibility: can the scene's dry cross-section reach the peak top displacement?

A run whose section closes its cavity (contact is not modelled) or whose solid solve fails
before the load peak can only stop badly, after minutes of coupled steps. This check ramps
the **dry** cross-section (cavity pressure 0, :class:`~orchestrator.models.slice.CrossSectionModel`
on the scene's mesh level) from rest towards the peak top displacement ``scene.amplitude``
and stops at the first increment that fails or whose side-wall closure reaches
:data:`~orchestrator.models.driver.CLOSURE_LIMIT`; the amplitude ratio A/H where that happens
is interpolated linearly within the increment.

Why the dry section: the exit section of a wet run is at p = 0, so it deforms like the dry
one (more, in generalized plane strain, where the exit sections shorten). Passing is thus
necessary, not sufficient: a scene just below the limit can still close in the run.

The section depends on the geometry, the tube, the matrix, the mesh level and the elements only
(:func:`orchestrator.models.slice.section_key`), so :class:`FeasibilityCheck` ramps each distinct key once, to the
largest |A/H| asked of it, and answers every smaller amplitude from that ramp. Ramps are kept
in the section-table cache (:func:`orchestrator.models.section_cache.cached_json`, keyed by the
section, the target and the solver's source), so a rerun or a new sweep over the same
section does not ramp again.

Cost (default geometry, 2 cores shared): about 0.1-0.3 s a section solve; the default
scene (A/H = -0.0125, coarse) takes 5 increments, a scene past the limit about 10.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass

from orchestrator.coupling.participants import SolidFailed
from orchestrator.models import section_cache
from orchestrator.models.driver import CLOSURE_LIMIT
from orchestrator.models.slice import CrossSectionModel, section_key
from orchestrator.problem.fields import SceneError
from orchestrator.problem.mesh import build_section_meshes
from orchestrator.problem.scene import Scene

log = logging.getLogger(__name__)

#: First A/H increment of the ramp (1). At the default geometry the closure rises by
#: about 36 per unit |A/H|, so this is ~0.09 of closure.
FIRST_STEP = 0.0025
#: Closure rise (1) aimed at per later increment. Linear interpolation within increments of
#: this size locates the limit to 5e-6 in A/H at the default geometry (measured against
#: increments five times smaller).
CLOSURE_STEP = 0.1
#: Largest growth of the increment from one to the next (the slope estimate may be poor).
STEP_GROWTH = 2.0


class InfeasibleScene(SceneError):
    """The scene's peak amplitude is past where its dry cross-section closes or fails.

    Attributes
    ----------
    limit_ratio : float
        A/H (1, negative) at which the dry section closes to ``CLOSURE_LIMIT`` or its solve
        fails.
    kind : str
        ``"closed"`` or ``"failed"``.
    """

    def __init__(self, message: str, limit_ratio: float, kind: str):
        super().__init__(message)
        self.limit_ratio = limit_ratio
        self.kind = kind


@dataclass(frozen=True)
class DryRamp:
    """The dry cross-section ramped from rest towards a target amplitude ratio.

    Attributes
    ----------
    mesh : str
        Mesh level of the section.
    reached_ratio : float
        A/H (1, <= 0) of the last increment solved below the closure limit.
    limit_ratio : float or None
        A/H (1, negative) where the section closes to ``CLOSURE_LIMIT`` (interpolated) or
        whose solve failed; None when the ramp reached its target below both.
    kind : str
        ``"closed"``, ``"failed"`` or ``""`` (target reached).
    closure : float
        Side-wall closure (1) at ``reached_ratio``.
    detail : str
        The solver's message when ``kind == "failed"``.
    increments : int
        Section solves done.
    wall_time_s : float
        Time of the ramp (s), section set-up included.
    """

    mesh: str
    reached_ratio: float
    limit_ratio: float | None
    kind: str
    closure: float
    detail: str
    increments: int
    wall_time_s: float

    def answers(self, ratio: float) -> bool:
        """Whether this ramp decides amplitude ratio ``ratio`` (it went as far, or stopped)."""
        return self.limit_ratio is not None or abs(ratio) <= abs(self.reached_ratio)

    def allows(self, ratio: float) -> bool:
        """Whether the dry section reaches A/H = ``ratio`` below the closure limit."""
        if self.limit_ratio is None:
            return abs(ratio) <= abs(self.reached_ratio)
        if self.kind == "failed":
            return abs(ratio) <= abs(self.reached_ratio)
        return abs(ratio) < abs(self.limit_ratio)

    def error(self, ratio: float) -> InfeasibleScene:
        """The one-line refusal of amplitude ratio ``ratio`` (one this ramp does not allow)."""
        where = f"loading.amplitude_ratio = {ratio:g}: the dry cross-section ({self.mesh} mesh)"
        if self.kind == "failed":
            return InfeasibleScene(
                f"{where} cannot be solved at A/H = {self.limit_ratio:.4g} (last solved at "
                f"{self.reached_ratio:.4g}: {self.detail.splitlines()[0]}); valid here: "
                f"|A/H| <= {abs(self.reached_ratio):.4g}",
                self.limit_ratio,
                self.kind,
            )
        return InfeasibleScene(
            f"{where} closes its cavity side walls to {100 * CLOSURE_LIMIT:.0f} % at A/H = "
            f"{self.limit_ratio:.4g} (contact is not modelled); valid here: |A/H| < "
            f"{abs(self.limit_ratio):.4g}",
            self.limit_ratio,
            self.kind,
        )


def dry_ramp(scene: Scene, target_ratio: float) -> DryRamp:
    """Ramp the dry cross-section of ``scene`` from rest to A/H = ``target_ratio``.

    Parameters
    ----------
    scene : Scene
        Its geometry, tube, matrix and mesh level are used (not its loading).
    target_ratio : float
        The amplitude ratio A/H (1, <= 0) to reach; the top face moves by A/H times the
        cell height.

    Returns
    -------
    DryRamp
        Where the ramp stopped and why.
    """
    start = time.perf_counter()
    height = scene.geometry.cell_height
    section = CrossSectionModel(scene, build_section_meshes(scene.geometry, scene.numerics.mesh))
    state = section.initial_state()
    a_prev, c_prev, step, n = 0.0, 0.0, FIRST_STEP, 0

    def stop(limit: float | None, kind: str, detail: str = "") -> DryRamp:
        ramp = DryRamp(
            scene.numerics.mesh, a_prev, limit, kind, c_prev, detail, n, time.perf_counter() - start
        )
        log.info(
            "dry section ramp (%s mesh) to A/H = %g: %d increments in %.2f s, %s",
            ramp.mesh,
            target_ratio,
            n,
            ramp.wall_time_s,
            f"{kind} at A/H = {limit:.4g}" if kind else f"closure {c_prev:.3f}",
        )
        return ramp

    while a_prev > target_ratio:
        a = max(a_prev - step, target_ratio)
        n += 1
        try:
            solved = section.solve(state, a * height, 0.0)
        except SolidFailed as exc:
            return stop(a, "failed", str(exc))
        c = solved.values["closure"]
        if c >= CLOSURE_LIMIT:
            return stop(a_prev + (CLOSURE_LIMIT - c_prev) / (c - c_prev) * (a - a_prev), "closed")
        # next increment: about CLOSURE_STEP of closure at the slope of this one
        slope = (c - c_prev) / (a_prev - a)
        step = min(CLOSURE_STEP / slope, STEP_GROWTH * step) if slope > 0 else STEP_GROWTH * step
        state, a_prev, c_prev = solved.state, a, c
    return stop(None, "")


class FeasibilityCheck:
    """Dry ramps cached by :func:`section_key`: one ramp per distinct section and reach."""

    def __init__(self) -> None:
        self._ramps: dict[str, DryRamp] = {}

    def ramp(self, scene: Scene, target_ratio: float) -> DryRamp:
        """The cached ramp of ``scene``'s section if it decides ``target_ratio``, else a new one."""
        key = section_key(scene)
        ramp = self._ramps.get(key)
        if ramp is None or not ramp.answers(target_ratio):
            ramp = self._ramps[key] = cached_ramp(scene, target_ratio)
        return ramp

    def check(self, scene: Scene) -> DryRamp:
        """Refuse ``scene`` if its dry section cannot reach its peak amplitude.

        Raises
        ------
        InfeasibleScene
            The message names ``loading.amplitude_ratio``, its value and the A/H at which the
            section closes or fails.
        """
        ratio = scene.loading.amplitude_ratio
        ramp = self.ramp(scene, ratio)
        if not ramp.allows(ratio):
            raise ramp.error(ratio)
        return ramp

    def prepare(self, scenes: Iterable[Scene]) -> None:
        """Ramp each distinct section once, to the largest |A/H| any of ``scenes`` asks of it."""
        largest: dict[str, Scene] = {}
        for s in scenes:
            key = section_key(s)
            if key not in largest or s.loading.amplitude_ratio < largest[key].loading.amplitude_ratio:
                largest[key] = s
        for s in largest.values():
            self.ramp(s, s.loading.amplitude_ratio)


def cached_ramp(scene: Scene, target_ratio: float) -> DryRamp:
    """:func:`dry_ramp` through the section-table cache (the same record a fresh ramp gives;
    its ``wall_time_s`` is the original ramp's)."""
    key = section_cache.record_key("dry_ramp", scene, target=target_ratio)
    return DryRamp(
        **section_cache.cached_json(key, lambda: dataclasses.asdict(dry_ramp(scene, target_ratio)))
    )


def check_feasible(scene: Scene) -> DryRamp:
    """Refuse ``scene`` if its dry cross-section closes or fails before its peak (see
    :meth:`FeasibilityCheck.check`)."""
    return FeasibilityCheck().check(scene)
