"""The CI hook of tests/conftest.py: a skip for a missing dependency fails in CI, others stay."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")
SUITE = """
import pytest

@pytest.mark.skipif(True, reason="flight_sim / jsbsim not available")
def test_e2e_flight():
    pass

def test_importorskip():
    pytest.importorskip("surely_not_a_module_uavctl_needs")

@pytest.mark.skipif(True, reason="CUDA not available")
def test_cuda():
    pass

def test_plain():
    pass
"""


@pytest.fixture
def suite(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.Pytester:
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("UAVCTL_STRICT_SKIPS", raising=False)
    pytester.makeconftest(CONFTEST.read_text().replace('pytest_plugins = ["pytester"]', ""))
    pytester.makepyfile(test_suite=SUITE)
    return pytester


def test_locally_missing_dependencies_skip(suite: pytest.Pytester) -> None:
    suite.runpytest().assert_outcomes(passed=1, skipped=3)


@pytest.mark.parametrize("env", [("CI", "true"), ("UAVCTL_STRICT_SKIPS", "1")])
def test_in_ci_missing_dependencies_fail(
    suite: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, env: tuple[str, str]
) -> None:
    monkeypatch.setenv(*env)
    result = suite.runpytest()
    # a skipif marker skips in setup, so it reports as an error; importorskip as a failure
    result.assert_outcomes(passed=1, skipped=1, failed=1, errors=1)
    assert result.ret != 0
    result.stdout.fnmatch_lines(["*missing dependency in CI (*flight_sim / jsbsim not available)*"])


def test_in_ci_a_module_level_importorskip_fails(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    # `pytest.importorskip` at module level skips the whole file at collection
    pytester.makeconftest(CONFTEST.read_text().replace('pytest_plugins = ["pytester"]', ""))
    pytester.makepyfile(
        test_module_skip='import pytest\npytest.importorskip("surely_not_a_module_uavctl_needs")\n'
        "def test_never_runs():\n    pass\n"
    )
    monkeypatch.delenv("UAVCTL_STRICT_SKIPS", raising=False)
    monkeypatch.delenv("CI", raising=False)
    pytester.runpytest().assert_outcomes(skipped=1)
    monkeypatch.setenv("CI", "true")
    result = pytester.runpytest()
    assert result.ret != 0
    result.stdout.fnmatch_lines(["*missing dependency in CI*surely_not_a_module_uavctl_needs*"])
