"""Draw docs/figures/architecture.png: how a ClosedLoop becomes machine code."""

from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import FancyBboxPatch

BOXES = {  # name: (x, y, width, height, colour, text)
    "components": (0.02, 0.50, 0.27, 0.44, "#dbe9f6", "system/  authoring/\n\nfrozen dataclasses:\nnumpy method and numba kernel\nside by side, same equation\n\nkernels() by role\nparams() the numbers"),
    "layout": (0.37, 0.80, 0.26, 0.14, "#fdebd0", "layout.py\nblocks, signals, PARAMS order,\nstatus codes"),
    "cache": (0.71, 0.76, 0.27, 0.18, "#f5eef8", "engine/cache.py\nper-user folder, lock; names hash\nthe sources; numba's cache=True\nkeeps the machine code"),
    "rhs": (0.37, 0.42, 0.26, 0.27, "#d5f5e3", "engine/codegen.py\n_rhs_template.py\n-> fuzzydob_rhs_<hash>.py\n\nevaluate, phi_sample,\ndiscrete_update"),
    "solver": (0.71, 0.42, 0.27, 0.27, "#d5f5e3", "solvers/_entries_template.py\n-> fuzzydob_entries_<hash>.py\n\nevaluate_held, guards, ...\nfor one signature each,\ncalled by address from\nsolvers/_solvers.py (compiled\nonce: dopri5, RK4, Euler)"),
    "loop": (0.02, 0.06, 0.27, 0.32, "#fef9e7", "ClosedLoop\none state vector\n[x | eta | W_hat | z]\n\nsimulate(loop, t_final, dt)"),
    "run": (0.37, 0.06, 0.61, 0.22, "#fdedec", "solvers/fixed.py and simulate.py:\npack(loop) -> P (one array per slot), record and workspace,\nstructure_array(entries), integrate(...) -> Result (.to_csv, .to_pandas, .plot)"),
}
# (from box, side), (to box, side), label
ARROWS = [
    (("components", "right"), ("rhs", "left"), "kernels, by object"),
    (("layout", "bottom"), ("rhs", "top"), "constants"),
    (("rhs", "right"), ("solver", "left"), "imported by"),
    (("solver", "top"), ("cache", "bottom"), "written to"),
    (("solver", "bottom"), ("run", "top"), "called by"),
    (("components", "bottom"), ("loop", "top"), "composed into"),
    (("loop", "right"), ("run", "left"), ""),
]


def anchor(name, side):
    x, y, w, h, *_ = BOXES[name]
    return {"left": (x, y + h / 2), "right": (x + w, y + h / 2), "top": (x + w / 2, y + h), "bottom": (x + w / 2, y)}[side]


def main():
    fig = Figure(figsize=(10, 5.2))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    for name, (x, y, w, h, colour, text) in BOXES.items():
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.01", fc=colour, ec="0.35"))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=8.5, family="monospace")
    for a, b, label in ARROWS:
        (xa, ya), (xb, yb) = anchor(*a), anchor(*b)
        ax.annotate("", xy=(xb, yb), xytext=(xa, ya), arrowprops={"arrowstyle": "->", "color": "0.3", "lw": 1.2})
        if label:
            vertical = xa == xb
            ax.text((xa + xb) / 2 + (0.01 if vertical else 0), (ya + yb) / 2 + (0 if vertical else 0.015), label,
                    ha="left" if vertical else "center", va="center", fontsize=7.5, color="0.25", style="italic")
    out = Path(__file__).parent / "figures" / "architecture.png"
    fig.savefig(out, dpi=130)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
