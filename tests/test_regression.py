"""The regression set (cases/regression) against its stored baselines: ``pytest -m regression``.

One test per case, each a ``macfsi regress CASE`` run. The cheap cases (``ci = true``,
about 1 min on 2 cores together) also run in the default test run and so in CI; the others
are ``slow``. A failure prints the regress table of the quantities that moved. A change
that moves the answers on purpose updates the baselines: ``macfsi regress --update``.
"""

import pytest

from orchestrator.workflows.regress import load_set, regress, table_text

SET = load_set("cases/regression")


def _param(case):
    marks = [pytest.mark.regression]
    if case.kind != "solid" and case.scene.numerics.fidelity == "3d":
        marks.append(pytest.mark.openfoam)
    if not case.ci:
        marks.append(pytest.mark.slow)
    return pytest.param(case.name, marks=marks, id=case.name)


@pytest.mark.parametrize("name", [_param(c) for c in SET.cases])
def test_the_case_matches_its_baseline(name, tmp_path):
    result = regress(SET.select([name]), tmp_path, progress=False)
    assert result.checks, f"{name}: nothing compared"
    assert not result.failed, f"{name} moved from its baseline:\n{table_text(result.failed)}"
