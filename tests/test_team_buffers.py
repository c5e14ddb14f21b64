"""The team step's buffers, allocated once per run, hold every coupling table the run hands it.

The compiled team step writes a robot's coupling rows into buffers sized when
the run starts (``TeamCore``) and checks no size itself, so the sizing must
cover the largest table of the run: in a hybrid run, while the modes blend, a
robot has both graphs' couplings at once.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario


def test_a_blending_hybrid_run_needs_no_more_room_than_sized_at_the_start() -> None:
    sim = Simulation(build_scenario(resolve_settings("hybrid", None, []), "composite"))
    sim.step()
    core = sim.team.core
    assert core is not None
    sized = core.most_couplings
    largest, blends = 0, set()
    while not sim.done:
        sim.step()
        ptr = core._coupling_table()[0]
        largest = max(largest, int(np.max(np.diff(ptr))))
        blends.add(round(sim.team.blend, 6))
    assert any(0.0 < b < 1.0 for b in blends)  # the run blends the two graphs
    single = max(len(sim.team.single_graph.couplings_of(i)) for i in range(4))
    dual = max(len(sim.team.dual_graph.couplings_of(i)) for i in range(4))
    assert largest > max(single, dual)  # a blend has more couplings than either graph alone
    assert largest <= sized and core.most_couplings == sized  # never grown: sized right at the start


def test_buffers_grow_when_a_coupling_table_outgrows_them() -> None:
    sim = Simulation(build_scenario(resolve_settings("dual", None, []), "curved"))
    sim.step()
    core = sim.team.core
    core._size_buffers(0)  # as if sized for no couplings
    core._static = None
    before = sim.run()
    again = Simulation(build_scenario(resolve_settings("dual", None, []), "curved")).run()
    assert core.most_couplings > 0
    assert np.array_equal(before.inputs, again.inputs)
