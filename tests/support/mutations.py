"""Hypothesis strategies shared by the parser tests: valid files, randomly damaged."""

from __future__ import annotations

from hypothesis import strategies as st

SPECIAL = list("=()[]{}<>\"',;#:/*^\\\n\r\t \x00-+.eE0123456789")
TOKENS = ["nan", "inf", "1e999", "-1e308", "1e-400", "END", "END_GROUP", "GROUP = G\n",
          "OBJECT = IMAGE\n", "PROPERTY='X'", "LBLSIZE=10", "Model = CAHVORE3,", "S =\n",
          "(", ")", "((", "\"", "'", "<deg>", "/*", "*/", "2#101#", "9" * 400, "\ufeff",
          "null", "[]", "{}", "!!opencv-matrix", "%YAML:1.0\n"]  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn, seeds: list[str]) -> str:
    """A seed file with 1 to 4 random edits: lines deleted, duplicated, swapped, characters
    replaced or inserted, spans deleted, truncation."""
    text = draw(st.sampled_from(seeds))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["del", "dup", "swap", "char", "insert", "span", "cut"]))
        lines = text.splitlines(keepends=True)
        if op in ("del", "dup", "swap") and lines:
            i = draw(st.integers(0, len(lines) - 1))
            j = draw(st.integers(0, len(lines) - 1))
            if op == "del":
                del lines[i]
            elif op == "dup":
                lines.insert(j, lines[i])
            else:
                lines[i], lines[j] = lines[j], lines[i]
            text = "".join(lines)
            continue
        pos = draw(st.integers(0, len(text)))
        if op == "char" and pos < len(text):
            c = draw(st.sampled_from(SPECIAL) | st.characters())
            text = text[:pos] + c + text[pos + 1 :]
        elif op == "insert":
            piece = draw(st.sampled_from(TOKENS) | st.text(max_size=4))
            text = text[:pos] + piece + text[pos:]
        elif op == "span":
            text = text[:pos] + text[pos + draw(st.integers(1, 40)) :]
        elif op == "cut":
            text = text[:pos]
    return text
