"""The standard figures of a sweep's table (``uav-twin sweep --plot DIR``): each figure of merit
(objective, fleet size, flown objective, ...) against each swept numeric field, one line per value of
the other swept fields, failed cells left out.  PNGs under ``DIR/figures/``."""

from __future__ import annotations

import tomllib
from pathlib import Path

from uav_twin.twin.model.errors import UavTwinError

#: the columns plotted, where a table has them, with their axis labels
MERITS = {
    "objective": "objective (Eq. 8)",
    "flown_objective": "flown objective",
    "perpetual": "perpetual fleet size (UAVs)",
    "one_day": "one-day fleet size (UAVs)",
    "served_users": "served users (day)",
    "gap": "gap to the bound",
    "wall_s": "wall time per cell, s",
}


def load_table(out: Path):
    """The sweep's results table and its grid keys (from the sweep file it copied)."""
    import pandas as pd

    table, spec = out / "results.parquet", out / "sweep.toml"
    if not table.is_file() or not spec.is_file():
        raise UavTwinError(
            f"--plot {out}: no sweep results there (run 'uav-twin sweep FILE --out {out}' first)"
        )
    keys = list(tomllib.loads(spec.read_text()).get("grid", {}))
    return pd.read_parquet(table), keys


def write_figures(out: Path) -> list[Path]:
    """Draw the figures; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    df, keys = load_table(out)
    ok = df[df["status"] == "ok"] if "status" in df else df
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    written = []
    numeric = [k for k in keys if k in ok and pd.api.types.is_numeric_dtype(ok[k]) and ok[k].nunique() > 1]
    for x in numeric or keys[:1]:
        others = [k for k in keys if k != x and k in ok]
        for merit, label in MERITS.items():
            if merit not in ok or ok[merit].isna().all():
                continue
            fig, ax = plt.subplots(figsize=(6.4, 4.0))
            groups = ok.groupby(others, dropna=False) if others else [((), ok)]
            for name, g in groups:
                g = g.sort_values(x)
                values = name if isinstance(name, tuple) else (name,)
                tag = ", ".join(f"{k}={v}" for k, v in zip(others, values, strict=True))
                ax.plot(g[x].astype(str) if x not in numeric else g[x], g[merit], "o-", label=tag or merit)
            ax.set_xlabel(x)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if others:
                ax.legend(fontsize=7)
            fig.tight_layout()
            f = fig_dir / f"{merit}_vs_{x.replace('.', '_')}.png"
            fig.savefig(f, dpi=110)
            plt.close(fig)
            written.append(f)
    return written
