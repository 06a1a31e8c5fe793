"""The README's library example runs as written, and the docs stay in step with the code.

The example (the README's first ```python block) is run in-process on a tiny rendered scene, with
its sequence path (``SEQ = "myseq"``) and particle count (``"filter.particles", 300``) replaced:
if the example stops working, or stops having those two settings, this test fails. The README's
links must exist, and docs/formats.md must list every configuration key with its default and
every subject measurement; ``python tests/test_readme.py`` prints the configuration table from
the code.
"""

import ast
import dataclasses
import inspect
import re
import textwrap
from pathlib import Path

import pytest
import torch

from torchmocap.body import SubjectMeasurements
from torchmocap.config import TrackConfig
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SEQ_LINE = 'SEQ = "myseq"'
PARTICLES = '"filter.particles", 300'


def readme_example() -> str:
    """The first ```python block of the README."""
    match = re.search(r"^```python\n(.*?)^```", README.read_text(), re.S | re.M)
    assert match, "README.md has no ```python block"
    return match.group(1)


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    """A 1 s, 160 x 120 stereo scene with ground truth."""
    out = tmp_path_factory.getbasetemp() / "tiny_scenes" / "readme_wave"
    if not (out / "meta.yaml").is_file():
        make_scene("procedural:wave", "clean", 1.0, 0, out, width=160, height=120)
    return out


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def test_readme_example_runs(tiny_scene, capsys):
    code = readme_example()
    for anchor in (SEQ_LINE, PARTICLES):
        assert code.count(anchor) == 1, f"the README example must contain {anchor!r} once (the test substitutes it)"
    code = code.replace(SEQ_LINE, f"SEQ = {str(tiny_scene)!r}").replace(PARTICLES, '"filter.particles", 40')
    namespace = {"__name__": "readme_example"}
    exec(compile(code, str(README), "exec"), namespace)

    frames = len(open_sequence(tiny_scene))
    results = namespace["results"]
    assert frames == 30 and len(results) == frames
    assert namespace["cfg"].filter.particles == 40
    assert [r.index for r in results] == list(range(frames))
    for r in results:
        assert r.keypoints_mm.shape == (11, 3)
        assert torch.isfinite(r.keypoints_mm).all() and torch.isfinite(r.q).all()
        assert r.state in ("searching", "tracking", "lost") and 0.0 <= r.confidence <= 1.0
    assert len(capsys.readouterr().out.splitlines()) == frames  # one printed line per frame


def test_readme_names_no_folder_outside_the_repository():
    assert "../" not in README.read_text()


def test_readme_links_exist():
    text = README.read_text()
    links = re.findall(r"\]\(((?:docs|configs)/[^)#\s]+)", text) + re.findall(r"`(configs/[\w.]+\.yaml)`", text)
    assert links
    missing = [link for link in links if not (ROOT / link).exists()]
    assert not missing, f"README.md links to missing files: {missing}"


def _formats_key_table() -> dict[str, str]:
    """``section.key -> default`` of the configuration table in docs/formats.md §3."""
    text = (ROOT / "docs" / "formats.md").read_text()
    section = text[text.index("\n## 3. "):text.index("\n## 4. ")]
    rows = re.findall(r"^\| `([a-z_]+\.[a-z_0-9]+)` \| ([^|]*) \|", section, re.M)
    return {key: default.strip() for key, default in rows}


def _doc_value(value) -> str:
    """A default as the table writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"`{value}`"
    if isinstance(value, tuple):
        return "[" + ", ".join(_doc_value(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.4g}" if value != int(value) else f"{value:.1f}"
    return str(value)


def _field_docs(cls) -> dict[str, str]:
    """``field -> docstring`` (the string literal below each field), whitespace collapsed."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {a.target.id: " ".join(b.value.value.split()) for a, b in zip(body, body[1:])
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)}


def _first_sentence(doc: str, longest: int = 180) -> str:
    """The docstring's first sentence (more when the first is as short as "0: off."); one longer
    than ``longest`` characters is cut at its first ";" or ":" outside parentheses."""
    def top_level(text):  # (index, character) outside parentheses
        depth = 0
        for i, ch in enumerate(text):
            depth += {"(": 1, ")": -1}.get(ch, 0)
            if depth == 0:
                yield i, ch

    for i, ch in top_level(doc):
        rest = doc[i + 1:i + 3]
        ends = ch == "." and (rest == "" or (rest[:1] == " " and (rest[1:].isupper() or rest[1:].isdigit()
                                                                 or rest[1:] in ("(", "`"))))
        if ends and i >= 12 and doc[max(0, i - 3):i + 1] not in ("e.g.", "i.e.") and doc[i - 2:i + 1] != "...":
            doc = doc[:i + 1]
            break
    if len(doc) > longest:
        cut = next((i for i, ch in top_level(doc) if ch in ";:" and i > 40), None)
        if cut is not None:
            doc = doc[:cut] + " ..."
    return doc.replace("``", "`").replace("|", "\\|")


def key_table() -> str:
    """The configuration table of docs/formats.md §3, from the code: every key, its default and the
    first sentence of its docstring (``python tests/test_readme.py`` prints it)."""
    cfg = TrackConfig()
    lines = ["| key | default | meaning (the first sentence of the field's docstring) |", "|---|---|---|"]
    for section in dataclasses.fields(cfg):
        part = getattr(cfg, section.name)
        docs = _field_docs(type(part))
        lines.append(f"| **`{section.name}`** (`{type(part).__name__}`) | | |")
        lines += [f"| `{section.name}.{f.name}` | {_doc_value(getattr(part, f.name))} | {_first_sentence(docs[f.name])} |"
                  for f in dataclasses.fields(part)]
    return "\n".join(lines) + "\n"


def test_formats_lists_every_configuration_key_with_its_default():
    documented = _formats_key_table()
    cfg = TrackConfig()
    expected = {f"{section.name}.{f.name}": _doc_value(getattr(getattr(cfg, section.name), f.name))
                for section in dataclasses.fields(cfg) for f in dataclasses.fields(getattr(cfg, section.name))}
    assert sorted(documented) == sorted(expected), "docs/formats.md §3 and the configuration have different keys"
    wrong = {k: (documented[k], v) for k, v in expected.items() if documented[k] != v}
    assert not wrong, f"docs/formats.md §3 defaults differ from the code (documented, code): {wrong}"


def test_formats_lists_every_subject_measurement():
    text = (ROOT / "docs" / "formats.md").read_text()
    section = text[text.index("\n### 1.4 "):text.index("\n### 1.5 ")]
    documented = re.findall(r"^\| `([a-z_]+)` \| (?:mm|ratio) \|", section, re.M)
    assert documented == [f.name for f in dataclasses.fields(SubjectMeasurements)]


if __name__ == "__main__":
    print(key_table(), end="")
