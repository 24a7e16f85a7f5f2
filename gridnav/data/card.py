"""A grid file's dataset card, the model: its fields (:class:`Card`), read from a file's
attributes (:func:`read_card`) and checked (:func:`card_problems`: types, the licence's SPDX
form, the citation's BibTeX syntax, the URL's scheme). Needs no file and no other gridnav
module; :mod:`gridnav.data.annotate` adds the commands that change a file's card and write its
Markdown card.
"""


import re
from dataclasses import dataclass, fields, replace

from gridnav.errors import GridnavError, one_line

#: The card's root attributes, in the order a card shows them.
CARD_FIELDS = ("title", "description", "license", "citation", "authors", "url")


@dataclass(frozen=True)
class Card:
    """The dataset card of a grid file; None (or an empty tuple of authors) is absent."""

    title: str | None = None
    description: str | None = None
    license: str | None = None
    citation: str | None = None
    authors: tuple = ()
    url: str | None = None

    def attrs(self) -> dict:
        """The root attributes to write: the fields that are set."""
        return {k: v for k, v in self.as_dict().items() if v not in (None, [], "")}

    def as_dict(self) -> dict:
        """Every field, absent ones None and the authors a list: the card as JSON shows it."""
        return {f.name: list(self.authors) if f.name == "authors" else getattr(self, f.name) for f in fields(self)}

    def merged(self, other: "Card") -> "Card":
        """This card with every field that ``other`` sets replaced by ``other``'s."""
        return replace(self, **{k: v for k, v in vars(other).items() if v not in (None, (), "")})

    def problems(self) -> list[str]:
        """What is wrong with the values (see :func:`card_problems`)."""
        return card_problems(self.attrs())

    def checked(self, what: str) -> "Card":
        """Self, or a :class:`GridnavError` naming ``what`` and the first problem."""
        problems = self.problems()
        if problems:
            raise GridnavError(f"{what}: {problems[0]}")
        return self


def read_card(attrs) -> Card:
    """The card in an HDF5 object's attributes (absent fields None)."""
    values = {}
    for name in CARD_FIELDS:
        if name in attrs:
            value = attrs[name]
            if name == "authors":
                values[name] = tuple(_text(v) for v in (value if not isinstance(value, (str, bytes)) else [value]))
            else:
                values[name] = _text(value)
    return Card(**values)


def _text(value) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def card_problems(attrs) -> list[str]:
    """Problems of the card attributes present in ``attrs``: types, the licence's SPDX form,
    the citation's BibTeX syntax and the URL's scheme."""
    problems = []
    for name in CARD_FIELDS:
        if name not in attrs:
            continue
        value = attrs[name]
        if name == "authors":
            if isinstance(value, (str, bytes)):
                names = [value]
            else:
                names = value.tolist() if hasattr(value, "tolist") else list(value)
            if not names or not all(isinstance(v, (str, bytes)) and _text(v).strip() for v in names):
                problems.append("authors must be a list of non-empty names")
            continue
        if not isinstance(value, (str, bytes)):
            problems.append(f"{name} must be a string, got {type(value).__name__}")
            continue
        text = _text(value)
        if name == "license":
            problem = spdx_problem(text)
        elif name == "citation":
            problem = bibtex_problem(text)
        elif name == "url":
            problem = None if re.fullmatch(r"https?://[^\s/]+\S*", text) else (
                f"url {text!r} is not an http:// or https:// address")
        else:
            problem = None if text.strip() else f"{name} is empty"
        if problem:
            problems.append(problem)
    return problems


_SPDX_TOKEN = re.compile(r"\s*(\(|\)|[A-Za-z0-9.\-]+\+?|:|\S)")
_SPDX_ID = re.compile(r"(DocumentRef-[A-Za-z0-9.\-]+:)?(LicenseRef-[A-Za-z0-9.\-]+|[A-Za-z0-9][A-Za-z0-9.\-]*\+?)")


def spdx_problem(text: str) -> str | None:
    """None when ``text`` has the form of an SPDX licence expression (identifiers joined by
    AND, OR and WITH, in parentheses where needed: SPDX specification, annex D); else why not.
    The form only: an identifier is not looked up in the SPDX list."""
    tokens = [m.group(1) for m in _SPDX_TOKEN.finditer(text)]
    tokens = _join_refs(tokens)
    position = 0

    def identifier():
        nonlocal position
        if position < len(tokens) and tokens[position] not in ("(", ")", "AND", "OR", "WITH") \
                and _SPDX_ID.fullmatch(tokens[position]):
            position += 1
            return True
        return False

    def simple():
        nonlocal position
        if position < len(tokens) and tokens[position] == "(":
            position += 1
            if not expression() or position >= len(tokens) or tokens[position] != ")":
                return False
            position += 1
            return True
        if not identifier():
            return False
        if position < len(tokens) and tokens[position] == "WITH":
            position += 1
            return identifier()
        return True

    def expression():
        nonlocal position
        if not simple():
            return False
        while position < len(tokens) and tokens[position] in ("AND", "OR"):
            position += 1
            if not simple():
                return False
        return True

    if not text.strip():
        return "license is empty; give an SPDX identifier such as CC-BY-4.0"
    if expression() and position == len(tokens):
        return None
    near = tokens[position] if position < len(tokens) else "the end"
    return (f"license {text!r} is not an SPDX licence expression (at {near!r}); give an identifier such as "
            f"CC-BY-4.0, MIT or LicenseRef-NAME, joined by AND, OR or WITH")


def _join_refs(tokens):
    """DocumentRef-X : LicenseRef-Y as one token."""
    joined = []
    for token in tokens:
        if joined and (token == ":" or joined[-1].endswith(":")):
            joined[-1] += token
        else:
            joined.append(token)
    return joined


def bibtex_problem(text: str) -> str | None:
    """None when ``text`` parses as BibTeX with at least one entry (pybtex, strict); else why not."""
    try:
        from pybtex.database import parse_string
        from pybtex.scanner import PybtexSyntaxError
    except ImportError:  # pragma: no cover - a base dependency
        raise GridnavError("checking a citation needs pybtex: pip install pybtex") from None
    from pybtex.database import BibliographyDataError

    try:
        entries = parse_string(text, "bibtex").entries
    except (PybtexSyntaxError, BibliographyDataError) as error:
        return f"citation is not valid BibTeX: {one_line(error)}"
    if not entries:
        return "citation holds no BibTeX entry (expected @article{key, ...} or similar)"
    return None


#: The schema version that introduced the card.
CARD_VERSION = "1.1"
