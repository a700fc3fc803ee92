"""Dependency-free C99 source of exported steps: ``<name>.h``, ``<name>.c`` and a CSV ``harness.c``.

The step keeps its lag buffers in a caller-owned state struct (no heap, no globals that change): ring buffers
of a power-of-two length, one row per buffered signal. Each network is evaluated in the closed-loop kernel's
own arithmetic (:mod:`sysid.export.spec`): the same operations in the same order, so a double-precision build
reproduces the Python step to rounding. The only library functions are ``tanh`` and ``exp`` (``tanhf`` /
``expf`` in a float32 build). Everything compiles with ``cc -std=c99 -O2 *.c -lm``.

The harness reads a CSV record on standard input (a header row, then one sample per row; lines starting with
``#`` are skipped), takes the columns the step needs by name (``SIGNAL=COLUMN`` arguments map a signal to
another column), and prints one line per row: the output, or ``nan`` while the lags fill (networks; the
controller starts at rest and prints its command from the first row).
"""

from __future__ import annotations

import math

import numpy as np

from sysid.export.spec import ControllerStep, Net, NetworkStep

__all__ = ["controller_sources", "network_sources"]


class _Fmt:
    """Literals and types of one precision."""

    def __init__(self, dtype: str) -> None:
        self.single = dtype == "float32"
        self.real = "float" if self.single else "double"
        self.tanh = "tanhf" if self.single else "tanh"
        self.exp = "expf" if self.single else "exp"
        self.printf = "%.9g" if self.single else "%.17g"

    def lit(self, v: float) -> str:
        """A literal that parses back to exactly ``v`` (rounded to float32 first in a float32 build)."""
        f = float(np.float32(v)) if self.single else float(v)
        if not math.isfinite(f):
            raise ValueError(f"non-finite constant {v!r} in an exported network")
        s = repr(f)  # shortest round-trip decimal of the (float32-exact) double
        if "." not in s and "e" not in s:
            s += ".0"
        return s + "f" if self.single else s

    def array(self, a: np.ndarray, per_line: int = 4) -> str:
        """A C initializer: ``{...}`` for a vector, one ``{...}`` per row for a matrix."""
        a = np.asarray(a)
        if a.ndim == 2:
            return "{\n" + ",\n".join("    " + self.array(row, per_line).replace("\n", "\n    ") for row in a) + "\n}"
        flat = [self.lit(x) for x in np.ravel(a)]
        lines = [", ".join(flat[i:i + per_line]) for i in range(0, len(flat), per_line)]
        return "{\n    " + ",\n    ".join(lines) + "\n}"


def _pow2(n: int) -> int:
    p = 1
    while p < n:
        p *= 2
    return p


def _net_tables(net: Net, pfx: str, F: _Fmt) -> str:
    out = [f"/* {net.name}: {net.describe()} */"]
    for li, (W, b) in enumerate(net.layers):
        o, i = W.shape
        out.append(f"static const {F.real} {pfx}_WT{li}[{i}][{o}] = {F.array(W.T)}; /* W{li} transposed */")
        out.append(f"static const {F.real} {pfx}_B{li}[{o}] = {F.array(b)};")
    n = len(net.features)
    out.append(f"static const {F.real} {pfx}_SCALE[{n}] = {F.array(net.scale)};")
    out.append(f"static const {F.real} {pfx}_SHIFT[{n}] = {F.array(net.shift)};")
    return "\n".join(out) + "\n"


def _act_expr(act: str, v: str, F: _Fmt) -> str:
    one = F.lit(1.0)
    if act == "tanh":
        return f"{F.tanh}({v})"
    if act == "logistic":
        return f"{one} / ({one} + {F.exp}(-{v}))"
    if act == "relu":
        return f"({v} > {F.lit(0.0)} ? {v} : {F.lit(0.0)})"
    return v


def _net_function(net: Net, pfx: str, F: _Fmt, buf: str) -> str:
    """``static real <pfx>_eval(const state *s, unsigned t)``: gather, normalise, layers, denormalise, clip."""
    sizes = net.sizes
    P = pfx.upper()
    lines = [f"static {F.real} {pfx}_eval({buf}, unsigned t)", "{",
             f"    {F.real} z[{sizes[0]}];"]
    for li in range(len(net.layers) - 1):
        lines.append(f"    {F.real} h{li}[{sizes[li + 1]}];")
    lines += [f"    {F.real} y;", "    int o, j;"]
    for j, f in enumerate(net.features):
        v = f"s->buf[{f.row}][(t - {f.delay}u) & MASK]"
        if f.transform == "abs":
            v = f"s_abs({v})"
        elif f.transform == "sgn":
            v = f"s_sgn({v})"
        lines.append(f"    z[{j}] = {v} * {P}_SCALE[{j}] - {P}_SHIFT[{j}]; /* {f.label} */")
    # Each output's sum starts at its bias and adds the inputs in order, as the closed-loop kernel does; the
    # loops run over the outputs innermost (transposed weights), so the independent sums pipeline / vectorise.
    src = "z"
    last = len(net.layers) - 1
    for li in range(len(net.layers)):
        nout, nin = sizes[li + 1], sizes[li]
        dst = f"h{li}" if li < last else "a"
        if li == last:
            lines.append(f"    {F.real} a[{nout}];")
        lines += [f"    for (o = 0; o < {nout}; ++o) {dst}[o] = {P}_B{li}[o];",
                  f"    for (j = 0; j < {nin}; ++j) {{",
                  f"        const {F.real} x = {src}[j];",
                  f"        for (o = 0; o < {nout}; ++o) {dst}[o] += {P}_WT{li}[j][o] * x;",
                  "    }"]
        if li < last and net.activation != "identity":
            lines.append(f"    for (o = 0; o < {nout}; ++o) {dst}[o] = {_act_expr(net.activation, f'{dst}[o]', F)};")
        src = dst
    out = _act_expr(net.out_activation, "a[0]", F)
    lines.append(f"    y = {out} * {F.lit(net.out_scale)} + {F.lit(net.out_shift)};")
    if net.clip is not None:
        lo, hi = net.clip
        if not math.isinf(lo):
            lines.append(f"    if (y < {F.lit(lo)}) y = {F.lit(lo)};")
        if not math.isinf(hi):
            lines.append(f"    if (y > {F.lit(hi)}) y = {F.lit(hi)};")
    lines += ["    return y;", "}", ""]
    return "\n".join(lines)


_HELPERS = """static {r} s_abs({r} v) {{ return v < {z} ? -v : v; }}
static {r} s_sgn({r} v) {{ return v > {z} ? {o} : (v < {z} ? -{o} : {z}); }}
"""


def _preamble(name: str, F: _Fmt, nets: list[Net], what: str) -> str:
    used = {f.transform for n in nets for f in n.features}
    h = _HELPERS.format(r=F.real, z=F.lit(0.0), o=F.lit(1.0))
    keep = [ln for ln in h.splitlines() if ("s_abs" in ln and "abs" in used) or ("s_sgn" in ln and "sgn" in used)]
    return (f"/* {name}.c: {what}. Generated by python -m sysid.export; do not edit (re-export instead). */\n"
            f'#include <math.h>\n#include "{name}.h"\n\n#define MASK ({name.upper()}_BUFFER - 1u)\n\n'
            + ("\n".join(keep) + "\n\n" if keep else ""))


def _guard(name: str) -> str:
    return f"{name.upper()}_H"


def _state_api(step: NetworkStep | ControllerStep, F: _Fmt, *, defines: str = "", step_decl: str,
               decls: str = "") -> str:
    """The header's declarations, from the include guard on: the ring-buffer state and its functions.

    ``defines`` adds ``#define`` lines, ``step_decl`` is the documented ``<name>_step`` prototype, ``decls``
    further documented prototypes.
    """
    n, N = step.name, step.name.upper()
    return f"""#ifndef {_guard(n)}
#define {_guard(n)}

#ifdef __cplusplus
extern "C" {{
#endif

#define {N}_N_INPUTS {len(step.inputs)}
#define {N}_N_ROWS {len(step.rows)}
#define {N}_MAX_DELAY {step.max_delay}
#define {N}_BUFFER {_pow2(step.max_delay + 1)} /* ring-buffer length per row (power of two > MAX_DELAY) */
{defines}
typedef {F.real} {n}_real;

typedef struct {{
    {n}_real buf[{N}_N_ROWS][{N}_BUFFER]; /* rows: {', '.join(step.rows)} */
    unsigned pos;                     /* slot of the next sample */
    unsigned long n;                  /* samples stepped, saturating at MAX_DELAY + 1 */
}} {n}_state;

extern const char *const {n}_input_names[{N}_N_INPUTS];
extern const char *const {n}_output_name;

/* Zero the buffers (the state at rest, before the first sample). */
void {n}_init({n}_state *s);
/* Same as init: forget all past samples. */
void {n}_reset({n}_state *s);
{step_decl}
/* 1 once the last step read only real past samples (MAX_DELAY samples seen before it), else 0. */
int {n}_ready(const {n}_state *s);
{decls}
#ifdef __cplusplus
}}
#endif
#endif
"""


def _state_names(step: NetworkStep | ControllerStep, output_name: str) -> list[str]:
    """The source's input and output name tables that :func:`_state_api` declares."""
    n, N = step.name, step.name.upper()
    names = ", ".join(f'"{s}"' for s in step.inputs)
    return [f"const char *const {n}_input_names[{N}_N_INPUTS] = {{{names}}};",
            f'const char *const {n}_output_name = "{output_name}";', ""]


def _state_functions(step: NetworkStep | ControllerStep, F: _Fmt) -> list[str]:
    """The state functions that :func:`_state_api` declares, but ``<name>_step``."""
    n, N = step.name, step.name.upper()
    return [f"void {n}_reset({n}_state *s)\n{{\n    int r, k;\n    for (r = 0; r < {N}_N_ROWS; ++r)\n"
            f"        for (k = 0; k < {N}_BUFFER; ++k) s->buf[r][k] = {F.lit(0.0)};\n    s->pos = 0u;\n"
            f"    s->n = 0ul;\n}}\n",
            f"void {n}_init({n}_state *s) {{ {n}_reset(s); }}\n",
            f"int {n}_ready(const {n}_state *s) {{ return s->n > {N}_MAX_DELAY; }}\n"]


def network_sources(step: NetworkStep, dtype: str = "float64") -> dict[str, str]:
    """C sources of a network step.

    Parameters
    ----------
    step : NetworkStep
        The network with its inputs, lags and ring-buffer rows.
    dtype : {"float64", "float32"}
        The C ``real`` type.

    Returns
    -------
    dict of str to str
        File name -> text: ``<name>.h``, ``<name>.c``, ``harness.c``.
    """
    F = _Fmt(dtype)
    n, N = step.name, step.name.upper()
    R = len(step.rows)
    units = ", ".join(f"{s} [{step.units.get(s, '?')}]" for s in step.inputs)
    fb_decl = (f"/* Overwrite the output of the last step with a measured value (one-step prediction: call it after\n"
               f"   every step; to seed a free run, after each of the first {N}_MAX_DELAY steps). */\n"
               f"void {n}_set_output({n}_state *s, {n}_real y);\n") if step.feedback else ""
    clip = "" if step.net.clip is None else f", clipped to [{step.net.clip[0]:g}, {step.net.clip[1]:g}]"
    header = f"""/* {n}.h: {step.output} network step (NARX, {step.net.describe()}).
   Generated by python -m sysid.export; do not edit (re-export instead).

   Inputs (current sample, in this order): {units}.
   Output: {step.output} [{step.units.get(step.output, '?')}]{clip}.
   Usage: {n}_state s; {n}_init(&s); then per sample y = {n}_step(&s, in);
   the output is a complete regression once {n}_ready(&s) (after {N}_MAX_DELAY samples);
   before that the missing past samples read as zero. */
""" + _state_api(step, F, defines=f"#define {N}_FEEDBACK {1 if step.feedback else 0}\n", decls=fb_decl, step_decl=(
        f"/* Advance one sample: in[{N}_N_INPUTS] are the current inputs; returns the output at this sample. */\n"
        f"{n}_real {n}_step({n}_state *s, const {n}_real in[{N}_N_INPUTS]);"))
    body = [_preamble(n, F, [step.net], f"{step.output} network step"), *_state_names(step, step.output),
            _net_tables(step.net, "NET", F),
            _net_function(step.net, "net", F, f"const {n}_state *s"), *_state_functions(step, F)]
    step_lines = [f"{n}_real {n}_step({n}_state *s, const {n}_real in[{N}_N_INPUTS])", "{",
                  "    unsigned t = s->pos;", f"    {n}_real y;"]
    for k in range(len(step.inputs)):
        step_lines.append(f"    s->buf[{k}][t] = in[{k}];")
    step_lines.append("    y = net_eval(s, t);")
    if step.feedback:
        step_lines.append(f"    s->buf[{R - 1}][t] = y;")
    step_lines += ["    s->pos = (t + 1u) & MASK;", f"    if (s->n <= {N}_MAX_DELAY) s->n++;", "    return y;", "}", ""]
    body.append("\n".join(step_lines))
    if step.feedback:
        body.append(f"void {n}_set_output({n}_state *s, {n}_real y)\n{{\n"
                    f"    s->buf[{R - 1}][(s->pos - 1u) & MASK] = y;\n}}\n")
    return {f"{n}.h": header, f"{n}.c": "\n".join(body), "harness.c": _harness(step, F)}


def controller_sources(step: ControllerStep, dtype: str = "float64") -> dict[str, str]:
    """C sources of the NN-MRC controller step (``<name>.h``, ``<name>.c``, ``harness.c``).

    Parameters
    ----------
    step : ControllerStep
        Both networks, the gain, the command range and the shared rows.
    dtype : {"float64", "float32"}
        The C ``real`` type.

    Returns
    -------
    dict of str to str
    """
    F = _Fmt(dtype)
    n, N = step.name, step.name.upper()
    units = ", ".join(f"{s} [{step.units[s]}]" for s in step.inputs)
    header = f"""/* {n}.h: NN-MRC controller step (reference network -> f_des = g NN_ref -> inverse network -> current).
   Generated by python -m sysid.export; do not edit (re-export instead).

   reference: {step.reference.describe()}
   inverse:   {step.inverse.describe()}
   g = {step.gain!r} N/m, command range [{step.i_min!r}, {step.i_max!r}] A, controller interval {step.dt!r} s;
   the inverse network's past
   force lags read the {step.force_history or 'no'} force history.

   Inputs (current sample, in this order): {units}; damper convention: f > 0 with the damper's extension
   rate (f v > 0 dissipates). Output: the current command [A] in [i_min, i_max]; i_min when f_des opposes v.
   Usage: {n}_state s; {n}_init(&s); then per sample i = {n}_step(&s, in, &f_des) (f_des may be NULL).
   The state starts at rest (past samples zero), as the closed-loop simulation does. */
""" + _state_api(step, F, step_decl=(
        "/* Advance one controller sample; returns the current command [A] and stores f_des [N] if f_des != 0. */\n"
        f"{n}_real {n}_step({n}_state *s, const {n}_real in[{N}_N_INPUTS], {n}_real *f_des);"))
    body = [_preamble(n, F, [step.reference, step.inverse], "NN-MRC controller step"), *_state_names(step, "i_cmd"),
            _net_tables(step.reference, "REF", F), _net_tables(step.inverse, "INV", F),
            _net_function(step.reference, "ref", F, f"const {n}_state *s"),
            _net_function(step.inverse, "inv", F, f"const {n}_state *s"), *_state_functions(step, F)]
    z = F.lit(0.0)
    sl = [f"{n}_real {n}_step({n}_state *s, const {n}_real in[{N}_N_INPUTS], {n}_real *f_des)", "{",
          "    unsigned t = s->pos;", f"    {n}_real y_ref, fd, i;"]
    for k, sig in enumerate(step.inputs):
        r = step.row(sig)
        if r is not None:
            sl.append(f"    s->buf[{r}][t] = in[{k}]; /* {sig} */")
    sl.append("    y_ref = ref_eval(s, t);")
    if step.row("f_ref") is not None:
        sl.append(f"    s->buf[{step.row('f_ref')}][t] = y_ref;")
    sl.append(f"    fd = {F.lit(step.gain)} * y_ref;")
    if step.row("f_des") is not None:
        sl.append(f"    s->buf[{step.row('f_des')}][t] = fd;")
    v = step.inputs.index("v")
    lo, hi = F.lit(step.i_min), F.lit(step.i_max)
    sl += ["    i = inv_eval(s, t);",
           f"    if (i < {lo}) i = {lo};",
           f"    if (i > {hi}) i = {hi};",
           f"    if (fd * in[{v}] < {z}) i = {lo}; /* f_des not dissipative: the damper cannot push */"]
    if step.row("i_cmd") is not None:
        sl.append(f"    s->buf[{step.row('i_cmd')}][t] = i;")
    sl += ["    s->pos = (t + 1u) & MASK;", f"    if (s->n <= {N}_MAX_DELAY) s->n++;",
           "    if (f_des) *f_des = fd;", "    return i;", "}", ""]
    body.append("\n".join(sl))
    return {f"{n}.h": header, f"{n}.c": "\n".join(body), "harness.c": _harness(step, F)}


def _harness(step: NetworkStep | ControllerStep, F: _Fmt) -> str:
    n, N = step.name, step.name.upper()
    net = isinstance(step, NetworkStep)
    fb = net and step.feedback
    cols = list(step.inputs) + ([step.output] if fb else [])
    ncol = len(cols)
    names = ", ".join(f'"{c}"' for c in cols)
    if net:
        call = "y = " + f"{n}_step(&s, in);"
        usage = ("usage: %s [--one-step] [SIGNAL=COLUMN ...] < record.csv\\n" if fb
                 else "usage: %s [SIGNAL=COLUMN ...] < record.csv\\n")
    else:
        call = f"y = {n}_step(&s, in, 0);"
        usage = "usage: %s [SIGNAL=COLUMN ...] < record.csv\\n"
    fb_code = ""
    if fb:
        fb_code = (f"        if (one_step || row < {N}_MAX_DELAY) {n}_set_output(&s, out_meas);"
                   " /* measured output lags */\n")
    print_code = (f'        if ({n}_ready(&s)) printf("{F.printf}\\n", (double)y); else printf("nan\\n");\n' if net
                  else f'        printf("{F.printf}\\n", (double)y);\n')
    return f"""/* harness.c: run {n} over a CSV record from standard input; one output line per row.
   Generated by python -m sysid.export; do not edit.
   Columns read by name: {', '.join(cols)} (map another column with SIGNAL=COLUMN).{'''
   Output feedback: free run (the first MAX_DELAY measured outputs seed it), or --one-step
   (measured past outputs, series-parallel).''' if fb else ''}
   Build: cc -std=c99 -O2 *.c -lm */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "{n}.h"

#define NCOL {ncol}
#define LINE 65536

static char line[LINE];
static const char *const signal_names[NCOL] = {{{names}}};

/* strip the line end; returns 0 if the line did not fit */
static int chomp(char *p)
{{
    size_t k = strlen(p);
    int whole = k > 0 && p[k - 1] == '\\n';
    while (k > 0 && (p[k - 1] == '\\n' || p[k - 1] == '\\r')) p[--k] = '\\0';
    return whole || feof(stdin);
}}

/* next comma-separated field: trims blanks and double quotes; returns the start of the rest or 0 */
static char *field(char *p, char **start)
{{
    char *e = strchr(p, ',');
    char *end;
    if (e) *e = '\\0';
    while (*p == ' ' || *p == '\\t' || *p == '"') ++p;
    end = p + strlen(p);
    while (end > p && (end[-1] == ' ' || end[-1] == '\\t' || end[-1] == '"')) *--end = '\\0';
    *start = p;
    return e ? e + 1 : 0;
}}

int main(int argc, char **argv)
{{
    const char *want[NCOL];
    int at[NCOL];
    int c, k, one_step = 0;
    long row = 0, lineno = 0;
    {n}_state s;
    {n}_real in[NCOL], y{', out_meas = 0' if fb else ''};

    for (c = 0; c < NCOL; ++c) {{ want[c] = signal_names[c]; at[c] = -1; }}
    for (k = 1; k < argc; ++k) {{
        char *eq = strchr(argv[k], '=');
        int hit = 0;
        if (strcmp(argv[k], "--one-step") == 0 && {1 if fb else 0}) {{ one_step = 1; continue; }}
        if (eq) {{
            *eq = '\\0';
            for (c = 0; c < NCOL; ++c)
                if (strcmp(argv[k], signal_names[c]) == 0) {{ want[c] = eq + 1; hit = 1; }}
        }}
        if (!hit) {{
            fprintf(stderr, "{usage}", argv[0]);
            return 2;
        }}
    }}
    (void)one_step;
    do {{ /* header: the first line that is not a comment */
        if (!fgets(line, LINE, stdin)) {{ fprintf(stderr, "harness: no header row on standard input\\n"); return 2; }}
        ++lineno;
    }} while (line[0] == '#');
    if (!chomp(line)) {{ fprintf(stderr, "harness: header longer than %d characters\\n", LINE - 2); return 2; }}
    {{
        char *p = line, *f;
        int col = 0;
        while (p) {{
            p = field(p, &f);
            for (c = 0; c < NCOL; ++c)
                if (at[c] < 0 && strcmp(f, want[c]) == 0) at[c] = col;
            ++col;
        }}
    }}
    for (c = 0; c < NCOL; ++c)
        if (at[c] < 0) {{
            fprintf(stderr, "harness: column '%s' (signal '%s') not in the header; map it with %s=COLUMN\\n",
                    want[c], signal_names[c], signal_names[c]);
            return 2;
        }}
    {n}_init(&s);
    while (fgets(line, LINE, stdin)) {{
        char *p = line, *f, *endp;
        int col = 0, got = 0;
        ++lineno;
        if (line[0] == '#') continue;
        if (!chomp(line)) {{
            fprintf(stderr, "harness: line %ld longer than %d characters\\n", lineno, LINE - 2);
            return 2;
        }}
        if (line[0] == '\\0') continue;
        while (p) {{
            p = field(p, &f);
            for (c = 0; c < NCOL; ++c)
                if (at[c] == col) {{
                    double v = strtod(f, &endp);
                    if (endp == f || *endp != '\\0') {{
                        fprintf(stderr, "harness: line %ld, column '%s': '%s' is not a number\\n", lineno, want[c], f);
                        return 2;
                    }}
                    if (c < {N}_N_INPUTS) in[c] = ({n}_real)v;{' else out_meas = (' + n + '_real)v;' if fb else ''}
                    ++got;
                }}
            ++col;
        }}
        if (got < NCOL) {{
            fprintf(stderr, "harness: line %ld has %d fields; the header names more columns\\n", lineno, col);
            return 2;
        }}
        {call}
{fb_code}{print_code}        ++row;
    }}
    (void)row;
    return 0;
}}
"""
