"""Demonstrations in LeRobot's dataset format, both ways (``lavaman_rl.data.lerobot_export``).

    python recipes/lerobot_dataset.py store=DIR out=DATASET [fps=10] [robot_type=ur5e]
    python recipes/lerobot_dataset.py action=import dataset=DATASET store=DIR

``export`` writes every episode of the ``DemoStore`` at ``store`` (tabletop / OOPP, Franka Kitchen or
ManiSkill: any store the project's collectors write) as one LeRobotDataset v3.0 under ``out``;
``import`` appends every episode of a v3.0 dataset (this project's, or one LeRobot wrote) to the
store. Prints the summary as JSON.
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.lerobot_export import export_lerobot, import_lerobot_store


@hydra.main(version_base=None, config_path="config", config_name="lerobot_dataset")
def main(cfg: DictConfig) -> dict:
    if cfg.action == "export":
        if cfg.out is None:
            raise ValueError("action=export needs out=<new dataset root>")
        summary = export_lerobot(DemoStore(cfg.store), cfg.out, fps=int(cfg.fps), robot_type=cfg.robot_type)
    elif cfg.action == "import":
        if cfg.dataset is None:
            raise ValueError("action=import needs dataset=<LeRobot dataset root>")
        summary = {"dataset": str(cfg.dataset), "store": str(cfg.store),
                   "episodes_added": import_lerobot_store(cfg.dataset, DemoStore(cfg.store))}
    else:
        raise ValueError(f"action: expected 'export' or 'import', got {cfg.action!r}")
    print(json.dumps(summary, indent=1, default=str))
    return summary


if __name__ == "__main__":
    main()
