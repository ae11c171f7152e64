"""Suite-wide hook: in CI a test skipped for a missing dependency is a failure.

Locally a missing optional part (JSBSim, Ray, MAVProxy, …) skips the tests that need it. In CI
(`CI=true`, which .ci/run's caller sets, or `UAVCTL_STRICT_SKIPS=1`) everything of the test
extra is installed, so such a skip means a broken install that would hide the end-to-end flight
tests: the report turns it into a failure that names the reason. Skips for other reasons (no
CUDA device, a platform feature) stay skips.

The suite runs from the repository root wherever pytest was started (`pytest /path/to/tests`
from another folder): the tests name shipped files as `scenarios/…` and `policies/…`, as the
README's commands do.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

pytest_plugins = ["pytester"]  # tests/test_ci_skips.py runs the hook on a throwaway suite

# how the suite's skips for a missing dependency are worded (skipif reasons, importorskip)
MISSING_DEPENDENCY = re.compile(
    r"not installed|not available|not importable|could not import|no module named",
    re.IGNORECASE,
)
# hardware, not an install: CI machines have no accelerator
HARDWARE = re.compile(r"\bcuda\b|\bgpu\b|accelerator|\bdevice\b", re.IGNORECASE)


def pytest_sessionstart(session: pytest.Session) -> None:
    # relative paths in the tests mean the repository's files; tests that write chdir to tmp
    os.chdir(REPO_ROOT)


def strict_skips() -> bool:
    flag = os.environ.get("UAVCTL_STRICT_SKIPS") or os.environ.get("CI") or ""
    return flag.strip().lower() in {"1", "true", "yes"}


def skip_reason(report: pytest.TestReport) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Iterator[None]:
    outcome = yield
    report: pytest.TestReport = outcome.get_result()  # type: ignore[attr-defined]
    if not (report.skipped and strict_skips()):
        return
    if hasattr(report, "wasxfail"):  # an expected failure is not a skip for a dependency
        return
    reason = skip_reason(report)
    if MISSING_DEPENDENCY.search(reason) and not HARDWARE.search(reason):
        report.outcome = "failed"
        report.longrepr = (
            f"skipped for a missing dependency in CI ({reason}); install the test extra "
            "(pip install -e '.[test]') — CI must run every end-to-end test"
        )


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Iterator[None]:
    # a module-level `pytest.importorskip` skips at collection, which the hook above never sees
    outcome = yield
    report: pytest.CollectReport = outcome.get_result()  # type: ignore[attr-defined]
    if not (report.skipped and strict_skips()):
        return
    reason = skip_reason(report)  # type: ignore[arg-type]
    if MISSING_DEPENDENCY.search(reason) and not HARDWARE.search(reason):
        report.outcome = "failed"
        report.longrepr = (
            f"{collector.nodeid}: skipped for a missing dependency in CI ({reason}); install "
            "the test extra (pip install -e '.[test]') — CI must run every test"
        )
