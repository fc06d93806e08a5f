"""The mock cell: tissue scene, virtual D405, mock KUKA node, mock electrosurgical unit. Imports ``hardware``.

Re-exported here: the package's root exception and the light parts every user of the mock needs (the scene's
parameters, the mock's setting ranges, the sim wire's message kinds). The parts that pull in heavy libraries
— the virtual D405 (open3d), the tissue solver, the mock KUKA and the mock unit (zenoh) — are imported from
their own modules, so ``import sim_mock`` stays cheap for the cell configuration and the CLI.
"""

from sim_mock.errors import SimError
from sim_mock.mock_kuka_ranges import MOCK_KUKA_RANGES
from sim_mock.scene_params import SceneParams
from sim_mock.sim_wire import SimControlAction, SimEventKind, SimEventRecord, sim_truth_msg

__all__ = [
    "MOCK_KUKA_RANGES",
    "SceneParams",
    "SimControlAction",
    "SimError",
    "SimEventKind",
    "SimEventRecord",
    "sim_truth_msg",
]
