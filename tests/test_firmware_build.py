"""The firmware builds warning-free with gcc and clang as C11, and its frame parser survives
libFuzzer under AddressSanitizer and UBSan; the figures of benchmarks/bench_firmware.py agree
with a second computation.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess

import pytest
from firmware_tools import FIRMWARE

#: Seconds of fuzzing in the test run (``VIBROTEX_FUZZ_SECONDS`` overrides; the issue: bounded).
FUZZ_SECONDS = int(os.environ.get("VIBROTEX_FUZZ_SECONDS", "20"))


@pytest.mark.slow
@pytest.mark.parametrize("defs", ["", "-DVT_NO_TIME_SIGNAL"])  # with extension 1 and without
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_every_c_file_builds_as_c11_with_all_warnings_as_errors(tmp_path, cc, defs):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed")
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={tmp_path}", f"WARN_CCS={cc}", f"DEFS={defs}"]
        + ["warnings"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{cc}: -std=c11 -Wall -Wextra -Wpedantic -Werror" in proc.stdout


def test_a_signal_rate_that_does_not_divide_the_refresh_rate_is_a_build_error(tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make")
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={tmp_path}", f"CC={cc}"]
        + ["DEFS=-DVT_SIGNAL_RATE_HZ=700", "lib"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0 and "VT_SIGNAL_RATE_HZ must divide VT_REFRESH_HZ" in proc.stderr


def test_the_core_builds_for_a_cortex_m0_plus(tmp_path):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc is not installed (apt-get install gcc-arm-none-eabi)")
    proc = subprocess.run(
        [
            "make",
            "-s",
            "-C",
            str(FIRMWARE),
            f"BUILD={tmp_path}",
            "CROSS=arm-none-eabi-",
            "TARGET_FLAGS=-mcpu=cortex-m0plus -mthumb",
            "size",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "vt_device.o" in proc.stdout


def _op(code: int, payload: bytes) -> bytes:
    return bytes([code]) + struct.pack("<H", len(payload)) + payload


def seed_corpus(folder) -> None:
    """Programs for fuzz/fuzz_frame.c: a session that plays, ramps and times out; one that
    plays a time signal (extension 1) past its end."""
    folder.mkdir()
    hello = _op(1, bytes([1, 1]) + struct.pack("<HH", 1, 20))
    samples = struct.pack("<300h", *[(i * 997) % 60000 - 30000 for i in range(300)])
    upload = _op(2, b"\x00" + struct.pack("<d", 5.0) + samples)
    select, play = _op(1, b"\x02\x06\x00"), _op(1, b"\x03\x07")
    telemetry = _op(1, b"\x04\x0b\x01\x00")
    refresh = _op(3, bytes([40]) + struct.pack("<iHBB", 40_000_000, 34000, 10, 0))
    stop = _op(1, b"\x05\x08\x14\x00")
    read = _op(1, b"\x06\x0d" + struct.pack("<BIH", 0, 10, 200))
    (folder / "play").write_bytes(hello + upload + select + telemetry + play + refresh + stop)
    (folder / "heartbeat").write_bytes(hello + upload + select + play + refresh * 3 + read)
    hello_ext = _op(1, bytes([7, 1]) + struct.pack("<HHI", 1, 20, 1))
    signal = _op(1, b"\x08\x0e")
    (folder / "signal").write_bytes(hello_ext + upload + select + signal + refresh * 9 + stop)
    (folder / "garbage").write_bytes(_op(0, b"\x03\x01\x02\x00" + b"\x01" * 300 + b"\x00"))


@pytest.mark.slow
def test_frame_parser_survives_libfuzzer_with_asan_and_ubsan(tmp_path):
    if shutil.which("clang") is None:
        pytest.skip("clang is not installed: no libFuzzer (apt-get install clang)")
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "fuzz"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and "fuzzer" in proc.stderr and "cannot find" in proc.stderr:
        pytest.skip("clang has no libFuzzer runtime (apt-get install libclang-rt-14-dev)")
    assert proc.returncode == 0, proc.stderr
    seed_corpus(tmp_path / "seeds")
    (tmp_path / "corpus").mkdir()
    run = subprocess.run(
        [
            str(tmp_path / "fuzz_frame"),
            f"-max_total_time={FUZZ_SECONDS}",
            "-rss_limit_mb=1024",
            "-timeout=10",
            f"-artifact_prefix={tmp_path}/",
            str(tmp_path / "corpus"),
            str(tmp_path / "seeds"),
        ],
        capture_output=True,
        text=True,
        timeout=FUZZ_SECONDS + 120,
    )
    tail = run.stderr[-3000:]
    assert run.returncode == 0, tail
    assert "Done" in run.stderr and "ERROR" not in run.stderr, tail


@pytest.mark.slow
def test_bench_figures_agree_with_a_second_computation(firmware_build, tmp_path):
    from benchmarks import bench_firmware as bf

    out = firmware_build
    mem = bf.memory(tmp_path, "host")
    caps = subprocess.run(
        [str(out / "vibrotex-device"), "--caps"], capture_output=True, text=True, check=True
    )
    import json

    c = json.loads(caps.stdout)
    assert mem["sizeof_vt_device"] == c["sizeof_device"]  # size's .bss and the C sizeof
    tables = (c["slots"] + 1) * c["max_table"] * 2
    assert tables == c["table_bytes"] < mem["static_ram_bytes"] < tables + 16384
    assert mem["core_data_bss_bytes"] == 0  # everything lives in the one vt_device
    assert 1000 < mem["flash_bytes"] < 64 * 1024
    s = mem["stack_bytes"]
    assert 0 < s["refresh_interrupt"] and 0 < s["main_loop"] < 4096
    assert mem["stack_by_entry"]["vt_rx"]["chain"][0] == "vt_rx"


def test_worst_stack_is_the_deepest_chain_of_a_known_graph():
    from benchmarks.bench_firmware import parse_callgraph, worst_stack

    ci = (
        'node: { title: "a" label: "a\\nf.c:1:1\\n16 bytes (static)" }\n'
        'node: { title: "f.c:b" label: "b\\nf.c:2:1\\n40 bytes (static)" }\n'
        'node: { title: "c" label: "c\\nf.c:3:1\\n8 bytes (dynamic,bounded)" }\n'
        'node: { title: "memcpy" label: "memcpy" shape : ellipse }\n'
        'edge: { sourcename: "a" targetname: "f.c:b" label: "f.c:1:5" }\n'
        'edge: { sourcename: "a" targetname: "c" label: "f.c:1:9" }\n'
        'edge: { sourcename: "c" targetname: "f.c:b" label: "f.c:3:5" }\n'
        'edge: { sourcename: "f.c:b" targetname: "memcpy" label: "f.c:2:5" }\n'
    )
    frames, calls, dynamic = parse_callgraph([ci])
    assert frames == {"a": 16, "f.c:b": 40, "c": 8} and dynamic == {"c"}
    depth, chain, unknown = worst_stack("a", frames, calls)
    assert (depth, chain, unknown) == (16 + 8 + 40, ["a", "c", "b"], {"memcpy"})


@pytest.mark.slow
def test_the_rp2040_board_builds_with_the_pico_sdk(tmp_path):
    sdk = os.environ.get("PICO_SDK_PATH")
    if not sdk:
        pytest.skip("PICO_SDK_PATH is not set: the RP2040 board build needs the Pico SDK")
    for tool in ("cmake", "arm-none-eabi-gcc"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed")
    proc = subprocess.run(
        [
            "make",
            "-s",
            "-C",
            str(FIRMWARE),
            f"BUILD={tmp_path}",
            f"PICO_SDK_PATH={sdk}",
            "RP2040_CMAKE_FLAGS=-DVT_UF2=OFF",
            "rp2040",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (tmp_path / "rp2040" / "vibrotex_rp2040.elf").is_file()
    assert "warning:" not in proc.stdout + proc.stderr
