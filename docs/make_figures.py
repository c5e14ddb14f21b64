"""Make the figures quoted in README.md and docs/: `python docs/make_figures.py`.

Writes docs/figures/*.png (small PNGs, about 1200 px wide).
"""

from __future__ import annotations

from pathlib import Path

from formation_mpc import simulate
from formation_mpc.outputs.plots import grid_figure, save_figure

OUT = Path(__file__).parent / "figures"
RIGID = Path(__file__).parent.parent / "configs" / "rigid_dual.toml"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for strategy, title in (("single", "Single leader"), ("dual", "Dual leader")):
        runs = []
        for path in ("straight", "turn", "curved"):
            r = simulate(strategy=strategy, path=path)
            runs.append((r.scenario, r.log))
        fig = grid_figure(runs, title=f"{title} on the paper's three paths", width_in=12.0, row_height_in=3.2)
        print(save_figure(fig, OUT / f"paper_grid_{strategy}.png", dpi=100))
    runs = []
    for strategy, config in (("single", None), ("dual", None), ("hybrid", None), ("dual", RIGID)):
        r = simulate(strategy=strategy, path="composite", config_file=config)
        if config is not None:
            r.scenario = _renamed(r.scenario, "composite (rigid dual)")
        else:
            r.scenario = _renamed(r.scenario, f"composite ({strategy})")
        runs.append((r.scenario, r.log))
    fig = grid_figure(runs, title="The composite route: single, dual, hybrid, rigid dual", width_in=12.0,
                      row_height_in=3.2)
    print(save_figure(fig, OUT / "composite_strategies.png", dpi=100))


def _renamed(scenario, name: str):
    from dataclasses import replace

    return replace(scenario, name=name)


if __name__ == "__main__":
    main()
