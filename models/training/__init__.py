"""Training the model stack in the mock cell (torch; the ``train`` extra): data, autoencoder, T-REX reward,
PPO policy, BC baselines, evaluation, heat map, and the whole train → export → manifest pipeline.

Training code only: it may import ``sim_mock`` and ``runtime.perception`` (DESIGN: the training clouds pass
through the very perception code the runtime uses). Nothing on the runtime path imports this package.
Import the submodules explicitly (``from models.training.pipeline import train_stack``).
"""

__all__: list[str] = []
