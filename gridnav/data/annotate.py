"""A grid file's dataset card: under which licence and citation a receiving group may use it.

Schema 1.1 adds optional root attributes (``data/README.md``): ``title``, ``description``,
``license`` (an SPDX licence expression such as ``CC-BY-4.0`` or ``MIT OR Apache-2.0``),
``citation`` (BibTeX), ``authors`` (a list of names) and ``url``. :class:`Card` holds them
(the model, in :mod:`gridnav.data.card`, which the reader and the validator use); the
writers take one (``render-scene``, ``import-real``, ``merge``, ``import-zhu``),
:func:`annotate` changes them on an existing file without touching its data, and
:func:`write_card` writes the Markdown card of ``gridnav card``. A 1.0 file has no card and
stays valid.
"""

import json
import re
import shutil
from pathlib import Path, PurePath

import h5py

from gridnav.data.card import (  # noqa: F401  (the model's names are public here too)
    CARD_FIELDS,
    CARD_VERSION,
    Card,
    bibtex_problem,
    card_problems,
    read_card,
    spdx_problem,
)
from gridnav.data.dataset import GridFile
from gridnav.data.preview import png_bytes, render_preview
from gridnav.data.summary import rows, summary
from gridnav.data.transport import is_url, source_name
from gridnav.data.validate import validate
from gridnav.errors import GridnavError
from gridnav.outputs import (
    atomic_outputs,
    check_free_space,
    check_output_folder,
    deferred_signals,
    discard,
    file_sha256,
    output_folder,
    partial_path,
    publish,
    refuse_inputs,
)


def annotate(path, card: Card, *, clear=()) -> Card:
    """Set the fields ``card`` sets and remove those named in ``clear`` on the grid file at
    ``path``; returns the file's card after the change. The data are not rewritten or
    re-encoded: the file is copied byte for byte beside itself, the copy's attributes changed
    and the copy renamed onto the file, so an interruption leaves the file as it was."""
    path = Path(path)
    unknown = [name for name in clear if name not in CARD_FIELDS]
    if unknown:
        raise GridnavError(f"--clear {unknown[0]}: not a card field (one of {', '.join(CARD_FIELDS)})")
    card.checked(str(path))
    with GridFile(path):  # a grid file, whole and readable, before anything is copied
        pass
    tmp = partial_path(path)
    check_free_space(path, path.stat().st_size, "the annotated copy")
    try:
        shutil.copyfile(path, tmp)
        shutil.copymode(path, tmp)
        with h5py.File(tmp, "r+") as f:
            for name in clear:
                if name in f.attrs:
                    del f.attrs[name]
            f.attrs.update(card.attrs())
            schema_version = str(f.attrs["schema_version"])
            if schema_version == "1.0" and card.attrs():
                f.attrs["schema_version"] = CARD_VERSION
        with deferred_signals():
            publish(tmp, path)
    except BaseException:
        discard(tmp)
        raise
    with GridFile(path) as grid:
        return grid.card


def write_card(path, out):
    """Write the Markdown dataset card of the grid file at ``path`` to ``out`` and its preview
    image beside it (``NAME-preview.png``), both or neither; returns the image's path."""
    path, out = source_name(path), Path(out)
    image_path = out.with_name(f"{out.stem}-preview.png")
    refuse_inputs(out, [path])
    refuse_inputs(image_path, [path], "the preview beside -o")
    check_output_folder(out.parent)
    problems = validate(path)  # a card describes a file to others: only a file that validates
    if problems:
        more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise GridnavError(f"{path}: does not validate ({problems[0]}{more}), so no card was written; "
                           f"`gridnav validate {path}` lists every problem: mend the file or write it again")
    facts = summary(path)
    name = PurePath(urllib_path(path)).name if is_url(path) else path.name
    digest = "not computed for a file read over HTTP" if is_url(path) else f"`{file_sha256(path)}`"
    png = png_bytes(render_preview(path), image_path, "the preview")
    with GridFile(path) as grid:
        recorded = grid.provenance
    text = card_markdown(facts, recorded, name=name, digest=digest, preview=image_path.name)
    with output_folder(out.parent), atomic_outputs([out, image_path]) as (text_tmp, image_tmp):
        text_tmp.write_text(text, encoding="utf-8")
        image_tmp.write_bytes(png)
    return image_path


def card_markdown(facts: dict, recorded: dict, *, name: str, digest: str, preview: str) -> str:
    """The Markdown dataset card of a grid file, from its :func:`gridnav.data.summary.summary`
    ``facts`` and its ``recorded`` provenance (shown :func:`shareable`), the file's ``name``,
    its SHA-256 as shown (``digest``) and the preview image's file name (``preview``)."""
    card = facts["card"]
    with_data = {"file": name, "sha256": digest}
    provenance = shareable(recorded)
    made = _provenance_lines(provenance)
    provenance_json = json.dumps(provenance, indent=2, sort_keys=True)
    local = (["", "The writer's local folders, which the file's provenance records (it was written by an older "
              "gridnav, or with `gridnav --full-paths`), are left out here: names and SHA-256s say which files "
              "were used."] if provenance != recorded else [])
    title = card.get("title") or f"{facts['env_name']}: a gridnav grid environment"
    lines = [f"# {title}", ""]
    if card.get("description"):
        lines += [card["description"], ""]
    lines += ["| | |", "| --- | --- |", f"| file | `{with_data['file']}`, SHA-256 {with_data['sha256']} |"]
    lines += [f"| {name} | {value} |" for name, value in rows(facts)]
    if card.get("authors"):
        lines.append(f"| authors | {'; '.join(card['authors'])} |")
    if card.get("url"):
        lines.append(f"| url | <{card['url']}> |")
    lines += ["", "## How it was made", "", *made, *local, "", "<details><summary>Provenance, as recorded in the file"
              "</summary>", "", "```json", provenance_json, "```", "", "</details>", "",
              "## Preview", "", f"![top-down map and views]({preview})", "",
              "The map, with axes in metres (x right, y up): each kept cell a square, a green line where a "
              "move joins two cells, a red wall where two neighbouring cells are not joined, a tick towards "
              "each allowed forward move; rotation 0 faces +x, each step a quarter turn counter-clockwise. "
              "Beside it some states' views (view 0 first), numbered as on the map.", "", "## Licence", ""]
    lines += [f"[{card['license']}](https://spdx.org/licenses/) (SPDX)." if card.get("license") else
              "No licence is recorded in the file: ask its authors before using or redistributing it "
              "(`gridnav annotate FILE --license SPDX-ID` records one)."]
    lines += ["", "## Citation", ""]
    lines += (["```bibtex", card["citation"].strip(), "```"] if card.get("citation") else
              ["No citation is recorded in the file (`gridnav annotate FILE --citation refs.bib`)."])
    name = with_data["file"]
    lines += ["", "## Loading", "", "With gridnav (`pip install gridnav`; the schema is gridnav's `data/README.md`):",
              "", "```python", "from gridnav.dataset import GridFile", "",
              f'with GridFile("{name}") as grid:',
              "    views = grid.views(0)          # (K, H, W, 3) uint8: every view of state 0",
              "    moves = grid.next_state         # (N, 4) forward, backward, turn left, turn right; -1 blocked",
              "    distance = grid.distances()     # (N, N) shortest paths in actions; -1 unreachable",
              "```", "", "With plain h5py:", "", "```python", "import h5py", "",
              f'with h5py.File("{name}", "r") as f:',
              '    rgb = f["observations/rgb"]               # (N, K, H, W, 3) uint8, read lazily',
              '    valid = f["observations/valid"][()]       # (N, K) bool: which views exist',
              '    next_state = f["graph/next_state"][()]    # (N, 4) int32',
              '    pose = f["states/pose"][()]               # (N, 3) x, y (m), yaw (rad)',
              "```", ""]
    return "\n".join(lines)


#: An absolute local path as a provenance records it: /a/b, ~/a, C:\\a or C:/a.
_LOCAL_PATH = re.compile(r"(/|~/|[A-Za-z]:[\\/])\S*")


def shareable(value):
    """A provenance (any JSON value) with every absolute local path, as a value or a key,
    reduced to its name: what a card shows others of how a file was made."""
    if isinstance(value, dict):
        return {shareable(k) if isinstance(k, str) else k: shareable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [shareable(v) for v in value]
    if isinstance(value, str) and _LOCAL_PATH.fullmatch(value):
        return PurePath(value.replace("\\", "/")).name or value
    return value


def urllib_path(url: str) -> str:
    """The path part of a URL."""
    from urllib.parse import urlsplit

    return urlsplit(url).path


def _provenance_lines(provenance: dict) -> list[str]:
    """Markdown bullets: the command and versions, the source files and their hashes, the options."""
    lines = []
    command = provenance.get("command")
    versions = ", ".join(f"{name} {provenance[name]}" for name in ("gridnav", "mujoco") if provenance.get(name))
    if command:
        lines.append(f"- made by `{command}`" + (f" ({versions})" if versions else ""))
    for key, value in sorted(provenance.items()):
        if key.endswith("_sha256") and isinstance(value, str):
            source = provenance.get(key[:-len("_sha256")] + "_file") or provenance.get(key[:-len("_sha256")])
            lines.append(f"- from `{PurePath(str(source)).name if source else key[:-7]}`, SHA-256 `{value}`")
    options = provenance.get("options")
    if isinstance(options, dict):
        given = ", ".join(f"{k} = {v}" for k, v in sorted(options.items()) if v not in (None, "", "None"))
        if given:
            lines.append(f"- options: {given}")
    for key in ("merged_from", "free_cells", "blocked_moves"):
        if key in provenance:
            lines.append(f"- {key.replace('_', ' ')}: {provenance[key]}")
    return lines or ["- no provenance is recorded in the file"]
