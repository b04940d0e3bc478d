"""Render derived CasADi SX expressions as plain text or LaTeX.

CasADi prints SX with shared sub-expressions (@1, @2, ...) and its own operator
names; engineers reading the derivation want infix formulas in the paper's symbols.
"""

from __future__ import annotations

import casadi as ca

from .parameters import PARAMETER_NAMES

__all__ = ["symbol_names", "to_text", "to_latex"]

_LATEX_PARAMS = {"M_s": "M_s", "m_p": "m_p", "R": "R", "l": "l", "g": "g", "I_s": "I_s", "I_p": "I_p", "zeta": r"\zeta"}


def symbol_names(latex: bool = False) -> dict[str, str]:
    """Map CasADi symbol names (q_0, qd_1, p_5, ...) to the paper's symbols."""
    if latex:
        names = {"q_0": r"\theta", "q_1": r"\alpha", "qd_0": r"\dot\theta", "qd_1": r"\dot\alpha", "tau": r"\tau"}
        names.update({f"p_{i}": _LATEX_PARAMS[n] for i, n in enumerate(PARAMETER_NAMES)})
    else:
        names = {"q_0": "theta", "q_1": "alpha", "qd_0": "theta_dot", "qd_1": "alpha_dot", "tau": "tau"}
        names.update({f"p_{i}": n for i, n in enumerate(PARAMETER_NAMES)})
    return names


# Binding strength: higher binds tighter.
_PREC = {"add": 1, "neg": 2, "mul": 3, "pow": 4, "atom": 5}


def _render(e: ca.SX, names: dict[str, str], latex: bool) -> tuple[str, int]:
    if e.is_symbolic():
        return names.get(e.name(), e.name()), _PREC["atom"]
    if e.is_constant():
        v = float(e)
        text = f"{v:g}"
        return text, (_PREC["atom"] if v >= 0 else _PREC["neg"])
    op = e.op()

    def arg(i: int, min_prec: int) -> str:
        s, prec = _render(e.dep(i), names, latex)
        if prec < min_prec:
            return (r"\left(" + s + r"\right)") if latex else f"({s})"
        return s

    if op == ca.OP_ADD:
        return f"{arg(0, 1)} + {arg(1, 1)}", _PREC["add"]
    if op == ca.OP_SUB:
        return f"{arg(0, 1)} - {arg(1, 2)}", _PREC["add"]
    if op == ca.OP_NEG:
        return f"-{arg(0, 3)}", _PREC["neg"]
    if op == ca.OP_MUL:
        sep = r" \, " if latex else "*"
        return f"{arg(0, 3)}{sep}{arg(1, 4)}", _PREC["mul"]
    if op == ca.OP_TWICE:
        sep = r" \, " if latex else "*"
        return f"2{sep}{arg(0, 4)}", _PREC["mul"]
    if op == ca.OP_DIV:
        if latex:
            return rf"\frac{{{arg(0, 0)}}}{{{arg(1, 0)}}}", _PREC["atom"]
        return f"{arg(0, 3)}/{arg(1, 4)}", _PREC["mul"]
    if op == ca.OP_SQ:
        return (f"{arg(0, 5)}^2" if latex else f"{arg(0, 5)}**2"), _PREC["pow"]
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        if latex:
            return f"{arg(0, 5)}^{{{arg(1, 0)}}}", _PREC["pow"]
        return f"{arg(0, 5)}**{arg(1, 5)}", _PREC["pow"]
    funcs = {ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_SQRT: "sqrt", ca.OP_EXP: "exp", ca.OP_INV: "inv"}
    if op in funcs:
        inner, _ = _render(e.dep(0), names, latex)
        if latex:
            return rf"\{funcs[op]}\left({inner}\right)", _PREC["atom"]
        return f"{funcs[op]}({inner})", _PREC["atom"]
    # Any other operation: fall back to CasADi's own printing of the node.
    return str(e), _PREC["atom"]


def to_text(e: ca.SX) -> str:
    """Infix text of a scalar SX expression in the paper's symbol names."""
    return _render(ca.simplify(e), symbol_names(), latex=False)[0]


def to_latex(e: ca.SX) -> str:
    """LaTeX of a scalar SX expression in the paper's symbols."""
    return _render(ca.simplify(e), symbol_names(latex=True), latex=True)[0]
