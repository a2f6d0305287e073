"""Issue 10: what a protocol may read, write and open (the sandbox), and its one-line errors."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest

from experiment.cli import main
from experiment.errors import ProtocolError
from experiment.protocol.model import check_protocol, load_protocol
from experiment.session.orchestrate import RunOptions, run_protocol

PROTO = """\
format: vibrotex-protocol/1
study: {{name: sandbox}}
display: {{url: "{url}"}}
textures:
  - {{id: wood, {texture}}}
codec: {{curve: "{curve}"}}
conditions:
  {method}
design: {{repetitions: 1, practice_trials: 0}}
presentation: {{stimulus_s: 0.05, isi_s: 0.02, iti_s: 0.0}}
randomisation: {{seed: 3}}
"""

WHERE = re.compile(r":\d+:\d+: ")  # FILE:LINE:COL


def write_protocol(folder: Path, **kw) -> Path:
    fields = {
        "url": "loop://",
        "texture": "synthetic: wood",
        "curve": "fingertip-default",
        "method": "linear: {levels: [4]}",
        **kw,
    }
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / "p.yaml"
    p.write_text(PROTO.format(**fields))
    return p


def profile_csv(path: Path) -> Path:
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal(4000)) * 0.1
    path.write_text("height_um\n" + "\n".join(repr(float(v)) for v in x) + "\n")
    return path


def run(p: Path, tmp_path: Path, **kw) -> tuple[object, str]:
    out = io.StringIO()
    opts = RunOptions(
        protocol=str(p),
        participant="P01",
        responses="simulated",
        data_dir=str(tmp_path / "data"),
        time_scale=0.02,
        cache_dir=str(tmp_path / "cache"),
        device_check=False,
        verbose=False,
        **kw,
    )
    return run_protocol(opts, out=out), out.getvalue()


def test_a_protocol_wav_sink_cannot_replace_a_file_elsewhere(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    p = write_protocol(tmp_path / "proto", url=f"wav://{victim}?duration=0.01")
    with pytest.raises(ProtocolError) as e:  # v1: victim.txt became a WAV, the session ran
        run(p, tmp_path)
    assert WHERE.search(str(e.value)) and "display.url" in str(e.value)
    assert victim.read_text() == "precious\n"
    assert not (tmp_path / "victim.txt.json").exists()
    for bad in ("../victim.txt", "~/victim.txt"):
        p = write_protocol(tmp_path / "proto", url=f"wav://{bad}")
        _, problems = check_protocol(p)
        assert any("inside the data directory" in pr.message for pr in problems), problems


def test_a_protocol_wav_sink_writes_inside_the_data_directory(tmp_path):
    p = write_protocol(tmp_path / "proto", url="wav://plays/p{n}.wav?duration=0.01")
    result, _ = run(p, tmp_path)
    assert result.status == "completed"
    plays = sorted((tmp_path / "data" / "plays").glob("p*.wav"))
    assert len(plays) == 2 * result.completed


def test_spy_and_other_file_opening_handlers_are_refused_in_a_protocol(tmp_path):
    victim = tmp_path / "victim.log"
    victim.write_text("precious\n")
    for url in (f"spy://loop://?file={victim}", "alt:///dev/null?class=PosixPollSerial"):
        p = write_protocol(tmp_path / "proto", url=url)
        with pytest.raises(ProtocolError, match="not allowed in a protocol"):
            run(p, tmp_path)  # v1: spy:// truncated the victim even though the port failed
        assert victim.read_text() == "precious\n"
    for url in ("/etc/passwd", "socket://127.0.0.1:1", "/dev/ttyACM0", "COM3"):
        p = write_protocol(tmp_path / "proto", url=url)
        _, problems = check_protocol(p)
        assert bool(problems) == (url == "/etc/passwd"), (url, problems)


def test_a_protocol_cannot_read_a_file_outside_its_folder(tmp_path):
    secret = profile_csv(tmp_path / "secret.csv")
    for name in (str(secret), "../secret.csv"):
        p = write_protocol(tmp_path / "proto", texture=f'file: "{name}", dx_um: 0.5')
        proto, problems = check_protocol(p)  # v1: read it (and quoted it when it did not parse)
        assert proto is None and len(problems) == 1
        assert "outside the protocol's folder" in problems[0].message
        assert "--allow-path" in str(problems[0])
        assert WHERE.search(str(problems[0]))
        # allowed explicitly, it loads
        proto = load_protocol(p, allow=[tmp_path])
        assert proto.textures[0].file == secret.resolve()


def test_a_symbolic_link_out_of_the_folder_is_outside_too(tmp_path):
    secret = profile_csv(tmp_path / "secret.csv")
    (tmp_path / "proto").mkdir()
    (tmp_path / "proto" / "inside.csv").symlink_to(secret)
    p = write_protocol(tmp_path / "proto", texture='file: "inside.csv", dx_um: 0.5')
    _, problems = check_protocol(p)
    assert problems and "outside the protocol's folder" in problems[0].message


def test_curve_files_are_confined_too(tmp_path):
    curve = tmp_path / "curve.csv"
    curve.write_text("# source: test\nfrequency_hz,threshold_db_re_1um\n10,0\n1000,-20\n")
    p = write_protocol(tmp_path / "proto", curve=str(curve), method="threshold: {shift_db: [0]}")
    _, problems = check_protocol(p)
    assert problems and "codec.curve" in str(problems[0]) and "outside" in str(problems[0])
    assert load_protocol(p, allow=[tmp_path]).conditions


def test_validate_and_run_take_allow_path(tmp_path, capsys):
    (tmp_path / "shared").mkdir()
    profile_csv(tmp_path / "shared" / "t.csv")
    p = write_protocol(tmp_path / "proto", texture='file: "../shared/t.csv", dx_um: 0.5')
    assert main(["protocol", "validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside the protocol's folder" in err
    assert main(["protocol", "validate", str(p), "--allow-path", str(tmp_path / "shared")]) == 0


def test_the_device_on_the_command_line_is_the_experimenters_choice(tmp_path):
    wav = tmp_path / "elsewhere"
    wav.mkdir()
    p = write_protocol(tmp_path / "proto")
    result, _ = run(p, tmp_path, device=f"wav://{wav}/x{{n}}.wav?duration=0.01")
    assert result.status == "completed" and any(wav.glob("x*.wav"))


@pytest.mark.parametrize(
    "seed",
    ["0x" + "f" * 3700, "9" * 5000, "-" + "9" * 30, "0b" + "1" * 70000],
)
def test_huge_integers_are_one_line_errors(tmp_path, seed, capsys):
    p = write_protocol(tmp_path / "proto")
    p.write_text(p.read_text().replace("seed: 3", f"seed: {seed}"))
    assert main(["protocol", "validate", str(p)]) == 2  # v1: int-to-str limit traceback
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and WHERE.search(err) and len(err) < 400


@pytest.mark.parametrize(
    "layout",
    ["{s}\n", "{s}: 1\n", "format: {s}\n", "study: {{name: {s}}}\n", "textures: [{{id: {s}}}]\n"],
)
def test_a_file_that_is_no_protocol_is_not_echoed(tmp_path, capsys, layout):
    secret = "root:$6$saltsalt$5f4dcc3b5aa765d61d8327deb882cf99:19000:0:99999:7:::"
    p = tmp_path / "shadow"
    p.write_text(layout.format(s=repr(secret)))
    assert main(["protocol", "validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert err and secret[20:30] not in err  # v1 quoted keys whole, values to 60 characters


@pytest.mark.parametrize("opening", ["[", "{", "{a: "])
def test_deep_flow_nesting_stops_at_the_limit(tmp_path, capsys, opening):
    p = tmp_path / "deep.yaml"
    p.write_text(opening * 100_000)  # v1's scanner slowed down with every level (8 s)
    assert main(["protocol", "validate", str(p)]) == 2
    err = capsys.readouterr().err
    col = 64 * len(opening) + 1  # stopped at the 65th opening, not at the recursion limit
    assert err == f"{p}:1:{col}: nesting deeper than 64 levels\n"


def test_a_threshold_protocol_names_devices_as_a_rating_one(tmp_path):
    shipped = (Path(__file__).resolve().parents[1] / "protocols" / "thresholds.yaml").read_text()
    assert 'url: "loop://"' in shipped
    p = tmp_path / "t.yaml"
    victim = tmp_path / "victim.log"
    for url, refused in ((f"spy://loop://?file={victim}", True), ("socket://127.0.0.1:1", False)):
        p.write_text(shipped.replace('url: "loop://"', f'url: "{url}"'))
        _, problems = check_protocol(p)
        bad = [pr for pr in problems if "display.url" in str(pr)]
        assert bool(bad) == refused, problems
        assert not refused or (WHERE.search(str(bad[0])) and "not allowed" in str(bad[0]))
    assert not victim.exists()
