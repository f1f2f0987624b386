"""The runner's log checks on log text alone (no OpenFOAM run): each failure's exception."""

import pytest

from foam_case.errors import FoamFatalError, SolverNotConvergedError, StepNotRunError, check_log


@pytest.mark.parametrize(
    "text, code, error",
    [
        ("Time = 1\n--> FOAM FATAL IO ERROR: x\n", 1, FoamFatalError),
        ("Time = 1\n#0  Foam::error::printStack(Foam::Ostream&)\n", 136, FoamFatalError),
        (
            "DICPCG:  Solving for p, Initial residual = 1, Final residual = nan, No Iterations 3\nTime = 1\nEnd\n",
            0,
            SolverNotConvergedError,
        ),
        ("Starting time loop\n\nEnd\n", 0, StepNotRunError),
    ],
)
def test_log_checks(tmp_path, text, code, error):
    with pytest.raises(error):
        check_log(text, code, 1000, tmp_path, tmp_path / "log")


def test_a_stalled_solve_fails_only_above_the_stall_residual(tmp_path):
    """maxIter reached at a round-off floor (2.5e-6 <= 1e-5) is kept; at 1e-3 it fails."""
    line = "DICPCG:  Solving for p, Initial residual = 0.1, Final residual = {r}, No Iterations 1000\n"
    ok = "Time = 1\n" + line.format(r=2.45e-6) + "End\n"
    assert check_log(ok, 0, 1000, tmp_path, tmp_path / "log", stall_residual=1e-5) == ["1"]
    with pytest.raises(SolverNotConvergedError, match="hit maxIter 1000"):
        check_log(
            "Time = 1\n" + line.format(r=1e-3) + "End\n",
            0,
            1000,
            tmp_path,
            tmp_path / "log",
            stall_residual=1e-5,
        )
