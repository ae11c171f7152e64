"""The command line as a parent process uses it: READY on stdout, --duration, SIGTERM, errors."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from flight_sim.link import load_signing_key

BASE = [
    sys.executable,
    "-m",
    "flight_sim",
    "--bind-port",
    "0",
    "--base-port",
    "0",
    "--status-interval",
    "0",
]


def test_duration_prints_ready_and_exits() -> None:
    proc = subprocess.run(
        [
            *BASE,
            "--vehicles",
            "2",
            "--speed",
            "0",
            "--duration",
            "3",
            "--home",
            "47.0,8.0,400",
            "--airborne-alt",
            "20",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["READY"]


def test_sigterm_stops_cleanly() -> None:
    proc = subprocess.Popen(
        [*BASE, "--speed", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "READY"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--home", "47.0,8.0"], "--home '47.0,8.0'"),
        (["--home", "95,8,0"], "latitude"),
        (["--vehicles", "3", "--home", "1,2,3", "--home", "1,2,3"], "--home given 2 times"),
        (["--speed", "-1"], "--speed '-1'"),
        (["--alt-band", "50,10"], "MIN must be below MAX"),
        (["--fence-origin", "47,8"], "--fence-size-m"),
        (["--signing-key", "/nonexistent/key"], "--signing-key"),
    ],
)
def test_bad_options_name_option_and_value(args: list[str], needle: str) -> None:
    proc = subprocess.run(
        [*BASE, "--duration", "0", *args], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert needle in proc.stderr


def test_signing_key_formats(tmp_path) -> None:
    key = bytes(range(32))
    hex_file = tmp_path / "key.hex"
    hex_file.write_text(key.hex() + "\n")
    raw_file = tmp_path / "key.bin"
    raw_file.write_bytes(key)
    assert load_signing_key(str(hex_file)) == key
    assert load_signing_key(str(raw_file)) == key
    bad = tmp_path / "bad"
    bad.write_text("abc")
    with pytest.raises(ValueError, match="64 hex characters"):
        load_signing_key(str(bad))


def test_start_line_says_what_the_failsafe_timeouts_mean_at_this_speed() -> None:
    proc = subprocess.run(
        [*BASE, "--speed", "20", "--duration", "0.5", "--gcs-port", "14999"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "GCS heartbeat loss after 100 sim s (= 5 wall s at speed 20)" in proc.stderr
    assert "offboard setpoint loss after 20 sim s (= 1 wall s)" in proc.stderr
    assert "ground station link to 127.0.0.1:14999" in proc.stderr
    explicit = subprocess.run(
        [*BASE, "--speed", "20", "--duration", "0.5", "--gcs-timeout-s", "7"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "GCS heartbeat loss after 7 sim s (= 0.35 wall s at speed 20)" in explicit.stderr
    bad = subprocess.run(
        [*BASE, "--duration", "0", "--gcs-port-per-vehicle"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--gcs-port-per-vehicle needs --gcs-port" in bad.stderr
