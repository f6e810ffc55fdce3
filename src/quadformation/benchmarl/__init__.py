"""BenchMARL task family for quadformation (needs ``pip install 'quadformation[benchmarl]'``).

::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from quadformation.benchmarl import QuadformationTask

    experiment = Experiment(
        task=QuadformationTask.PAPER.get_from_yaml(),
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    )
    experiment.run()

One task per benchmark scenario (``quadformation.studies.benchmark.SUITES``), each built
on the native batched TorchRL env (``quadformation.make_torchrl_env``); see
docs/benchmarl.md. ``import quadformation`` does not import this subpackage (nor
torch, nor BenchMARL).
"""

from __future__ import annotations

from .task import (
    CONF_DIR,
    ENV_NAME,
    TASK_CONFIG_KEYS,
    QuadformationClass,
    QuadformationTask,
    TaskConfig,
    check_task_config,
)

__all__ = [
    "CONF_DIR",
    "ENV_NAME",
    "TASK_CONFIG_KEYS",
    "QuadformationClass",
    "QuadformationTask",
    "TaskConfig",
    "check_task_config",
]
