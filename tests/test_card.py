"""The dataset card (schema 1.1): licence, citation and the rest, written, changed, checked, shown."""

import hashlib

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.annotate import Card, annotate, bibtex_problem, spdx_problem
from gridnav.data.dataset import GridFile, write_grid
from gridnav.data.validate import validate

BIB = """@inproceedings{bian2021china,
  title = {Robot in a China Shop: Using Reinforcement Learning for Location-Specific Navigation Behaviour},
  author = {Bian, Xihan and Mendez, Oscar and Hadfield, Simon},
  booktitle = {ICRA},
  year = {2021}
}
"""


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("text", ["MIT", "CC-BY-4.0", "MIT OR Apache-2.0", "(MIT AND BSD-3-Clause) OR GPL-2.0-or-later",
                                  "GPL-2.0+ WITH Classpath-exception-2.0", "LicenseRef-our-lab-terms",
                                  "DocumentRef-spdx-tool-1.2:LicenseRef-MIT-Style-2", "CC0-1.0"])
def test_spdx_expressions_of_the_specification_pass(text):
    assert spdx_problem(text) is None


@pytest.mark.parametrize("text", ["", "MIT OR", "MIT AND (", "MIT Apache-2.0", "CC BY 4.0", "MIT/Apache-2.0", "AND",
                                  "(MIT", "MIT)", "MIT WITH", "-MIT"])
def test_malformed_licences_are_named(text):
    problem = spdx_problem(text)
    assert problem and "license" in problem


def test_citations_must_parse_as_bibtex_with_an_entry():
    assert bibtex_problem(BIB) is None
    assert "not valid BibTeX" in bibtex_problem("@article{x, title={unclosed")
    assert "no BibTeX entry" in bibtex_problem("Bian et al., ICRA 2021")
    assert "not valid BibTeX" in bibtex_problem("@misc{a, title={x}}\n@misc{a, title={y}}")  # a repeated key


def test_writers_store_the_card_and_readers_show_it(tmp_path):
    path = tmp_path / "g.h5"
    card = Card(title="L room", license="CC-BY-4.0", citation=BIB, authors=("Ada", "Grace"), url="https://x.org/d")
    grid = make_grid()
    grid.card = card
    write_grid(path, grid)
    with GridFile(path) as f:
        assert f.card == card and f.schema_version == "1.2"
    assert validate(path) == []
    info = CliRunner().invoke(main, ["info", str(path)])
    assert info.exit_code == 0 and "CC-BY-4.0" in info.output and "Ada; Grace" in info.output
    assert "@inproceedings{bian2021china" in info.output
    with pytest.raises(Exception, match="not an SPDX"):
        grid.card = Card(license="CC BY")
        write_grid(tmp_path / "bad.h5", grid)
    assert not list(tmp_path.glob("*bad*")) and not list(tmp_path.glob(".*partial*"))


def test_a_schema_1_0_file_without_a_card_stays_valid_and_readable(tmp_path):
    path = tmp_path / "old.h5"
    write_grid(path, make_grid())
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = "1.0"
    assert validate(path) == []
    with GridFile(path) as f:
        assert f.card == Card() and f.schema_version == "1.0"
    info = CliRunner().invoke(main, ["info", str(path)])
    assert info.exit_code == 0 and "no licence or citation recorded" in info.output


def test_validate_names_a_bad_card_written_by_another_tool(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    with h5py.File(path, "r+") as f:
        f.attrs.update({"license": "Apache 2", "citation": "@article{x, title = }", "url": "ftp://x",
                        "authors": np.array([b""], dtype=object)})
    problems = validate(path)
    assert any("not an SPDX" in p for p in problems) and any("not valid BibTeX" in p for p in problems)
    assert any("url" in p for p in problems) and any("authors" in p for p in problems)
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code == 1 and "license 'Apache 2'" in result.output


def test_annotate_changes_the_card_and_leaves_the_data_as_it_was(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    (tmp_path / "refs.bib").write_text(BIB)
    with GridFile(path) as f:
        rgb, next_state = f.rgb[()], f.next_state
    result = CliRunner().invoke(main, ["annotate", str(path), "--license", "CC-BY-4.0", "--citation",
                                       str(tmp_path / "refs.bib"), "--author", "Ada", "--title", "L room"])
    assert result.exit_code == 0, result.output
    assert "card updated" in result.output and "CC-BY-4.0" in result.output
    with GridFile(path) as f:
        assert f.card.license == "CC-BY-4.0" and f.card.citation == BIB and f.card.authors == ("Ada",)
        np.testing.assert_array_equal(f.rgb[()], rgb)
        np.testing.assert_array_equal(f.next_state, next_state)
    assert validate(path) == []
    # change one field, clear another: the rest stays
    result = CliRunner().invoke(main, ["annotate", str(path), "--license", "MIT", "--clear", "title"])
    assert result.exit_code == 0, result.output
    with GridFile(path) as f:
        assert f.card.license == "MIT" and f.card.title is None and f.card.authors == ("Ada",)
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.parametrize("args, message", [
    (["--license", "CC BY 4.0"], "not an SPDX"),
    (["--url", "example.org"], "not an http"),
    ([], "nothing to change"),
])
def test_annotate_refuses_bad_values_before_touching_the_file(tmp_path, args, message):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    before = digest(path)
    result = CliRunner().invoke(main, ["annotate", str(path), *args])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output
    assert digest(path) == before


def test_annotate_refuses_a_citation_that_is_not_bibtex_and_names_its_file(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    (tmp_path / "refs.bib").write_text("Bian et al. 2021")
    before = digest(path)
    result = CliRunner().invoke(main, ["annotate", str(path), "--citation", str(tmp_path / "refs.bib")])
    assert result.exit_code == 2 and "no BibTeX entry" in result.output and "refs.bib" in result.output
    assert digest(path) == before


def test_an_annotation_that_fails_half_way_leaves_the_file_as_it_was(tmp_path, monkeypatch):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    before = digest(path)

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(h5py.AttributeManager, "update", interrupted)
    with pytest.raises(KeyboardInterrupt):
        annotate(path, Card(license="MIT"))
    assert digest(path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["g.h5"]


def test_gridnav_card_writes_the_markdown_and_its_preview_together(tmp_path):
    path = tmp_path / "g.h5"
    grid = make_grid()
    grid.card = Card(title="L room", description="A test room.", license="CC-BY-4.0", citation=BIB)
    write_grid(path, grid)
    out = tmp_path / "README.md"
    result = CliRunner().invoke(main, ["card", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert text.startswith("# L room\n\nA test room.")
    for part in ("| states |", "## How it was made", "CC-BY-4.0", "```bibtex", "@inproceedings{bian2021china",
                 'h5py.File("g.h5", "r")', "from gridnav.dataset import GridFile", "![top-down map and views]"
                 "(README-preview.png)", digest(path)):
        assert part in text, part
    assert (tmp_path / "README-preview.png").stat().st_size > 0
    # a file without a card says so, and the card never overwrites its input
    bare = tmp_path / "bare.h5"
    write_grid(bare, make_grid())
    assert CliRunner().invoke(main, ["card", str(bare), "-o", str(tmp_path / "b.md")]).exit_code == 0
    assert "No licence is recorded" in (tmp_path / "b.md").read_text()
    before = digest(bare)
    refused = CliRunner().invoke(main, ["card", str(bare), "-o", str(bare)])
    assert refused.exit_code == 1 and digest(bare) == before


def test_a_card_for_sharing_names_files_and_hashes_without_the_writers_folders(tmp_path, monkeypatch):
    from scenes import write_scene

    # unset now, and unset again afterwards: `--full-paths` below sets it in this process
    monkeypatch.setenv("GRIDNAV_FULL_PATHS", "")
    monkeypatch.delenv("GRIDNAV_FULL_PATHS")
    scene = write_scene(tmp_path)
    out = tmp_path / "room.h5"
    rendered = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(out), "--size", "16x16", "--samples",
                                         "1", "--no-progress"])
    assert rendered.exit_code == 0, rendered.output
    with GridFile(out) as grid:
        provenance = grid.provenance
    assert provenance["scene_file"] == provenance["options"]["scene"] == "room.xml"
    assert len(provenance["scene_sha256"]) == 64 and str(tmp_path) not in str(provenance)
    card = tmp_path / "shared" / "room" / "README.md"  # a folder that does not exist yet is made
    result = CliRunner().invoke(main, ["card", str(out), "-o", str(card)])
    assert result.exit_code == 0, result.output
    assert str(tmp_path) not in card.read_text() and "room.xml" in card.read_text()
    assert "local folders" not in card.read_text()
    # the full paths only where asked for; a card of such a file (or an older one) leaves the folders out
    full = tmp_path / "full.h5"
    asked = CliRunner().invoke(main, ["--full-paths", "render-scene", str(scene), "-o", str(full), "--size", "16x16",
                                      "--samples", "1", "--no-progress"])
    assert asked.exit_code == 0, asked.output
    with GridFile(full) as grid:
        assert grid.provenance["scene_file"] == str(scene) and grid.provenance["options"]["scene"] == str(scene)
    assert CliRunner().invoke(main, ["card", str(full), "-o", str(tmp_path / "full.md")]).exit_code == 0
    text = (tmp_path / "full.md").read_text()
    assert str(tmp_path) not in text and "room.xml" in text and "local folders" in text


def test_card_refuses_a_file_that_does_not_validate_and_writes_nothing(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    with h5py.File(path, "r+") as f:
        f.attrs["license"] = "CC BY 4.0"  # malformed, as another tool might write it
    out = tmp_path / "cards" / "README.md"
    result = CliRunner().invoke(main, ["card", str(path), "-o", str(out)])
    assert result.exit_code == 1 and "does not validate" in result.output and "gridnav validate" in result.output
    assert not (tmp_path / "cards").exists()
    corrupt = tmp_path / "c.h5"
    write_grid(corrupt, make_grid())
    with h5py.File(corrupt, "r") as f:
        info = f["observations/pose"].id.get_chunk_info(0) if f["observations/pose"].chunks else None
        offset = info.byte_offset if info else f["observations/pose"].id.get_offset()
        size = info.size if info else 16
    raw = bytearray(corrupt.read_bytes())
    raw[offset:offset + size] = b"\x55" * size
    corrupt.write_bytes(bytes(raw))
    result = CliRunner().invoke(main, ["card", str(corrupt), "-o", str(out)])
    assert result.exit_code == 1 and "does not validate" in result.output, result.output
    assert not (tmp_path / "cards").exists()
