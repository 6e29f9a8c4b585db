"""A small text builder for generated source: lines, indentation, nothing else.

The emitters build text with plain ``str.format``-style f-strings and this builder; there is
no template engine. ``Text.render()`` returns the text with ``\\n`` line ends and exactly one
final newline, so that the output is byte-identical for the same input on every platform.
"""

from __future__ import annotations

import contextlib
import unicodedata

__all__ = ["Text", "ascii_text"]

#: Replacements for characters that appear in the docs and equations (MODEL.md uses them);
#: generated PLC sources are plain ASCII so that every compiler and editor accepts them.
_ASCII = {
    "§": "Sec. ", "θ": "theta", "Θ": "Theta", "η": "eta", "ω": "omega", "Ω": "Omega",
    "τ": "tau", "λ": "lambda", "μ": "mu", "µ": "u", "σ": "sigma", "Σ": "Sigma", "ρ": "rho",
    "α": "alpha", "β": "beta", "γ": "gamma", "Γ": "Gamma", "δ": "delta", "Δ": "Delta",
    "ε": "eps", "φ": "phi", "ψ": "psi", "π": "pi", "ξ": "xi", "ζ": "zeta", "κ": "kappa",
    "ν": "nu", "χ": "chi", "·": "*", "×": "x", "−": "-", "–": "-", "—": "-", "≤": "<=",
    "≥": ">=", "≠": "<>", "→": "->", "←": "<-", "≈": "~", "±": "+-", "²": "^2", "³": "^3",
    "½": "1/2", "‖": "||", "∞": "inf", "√": "sqrt", "∑": "sum", "‘": "'", "’": "'",
    "“": '"', "”": '"', "…": "...", "°": " deg", "ˆ": "^", "̂": "^",
}


def ascii_text(s: str) -> str:
    """``s`` as printable ASCII (Greek letters spelled out, other symbols approximated)."""
    out = []
    for ch in s:
        if ch == "\t":
            out.append("    ")
        elif 32 <= ord(ch) < 127 or ch == "\n":
            out.append(ch)
        elif ch in _ASCII:
            out.append(_ASCII[ch])
        else:
            base = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
            out.append(base if base else "?")
    return "".join(out)


class Text:
    """Lines with an indentation level; ``with t.indent():`` nests."""

    def __init__(self, unit: str = "    "):
        self.unit = unit
        self.level = 0
        self.lines: list[str] = []

    def line(self, s: str = "") -> Text:
        self.lines.append((self.unit * self.level + s) if s else "")
        return self

    def extend(self, lines) -> Text:
        for s in lines:
            self.line(s)
        return self

    def block(self, text: str) -> Text:
        """Append pre-formatted multi-line text at the current indentation."""
        for s in text.split("\n"):
            self.line(s)
        return self

    @contextlib.contextmanager
    def indent(self, n: int = 1):
        self.level += n
        try:
            yield self
        finally:
            self.level -= n

    def render(self) -> str:
        body = "\n".join(s.rstrip() for s in self.lines).rstrip("\n")
        return body + "\n"
