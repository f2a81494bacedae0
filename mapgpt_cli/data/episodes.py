"""R2R and REVERIE episodes, expanded per instruction with the official instruction ids.

Splits: `train`, `val_seen`, `val_unseen`, `test` for both datasets, plus the paper's
evaluation subsets `72scenes` (R2R) and `val_unseen_500` (REVERIE), drawn by seeded
sampling that gives the same subset on every machine.
"""

from __future__ import annotations

import random
from collections import defaultdict
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from mapgpt_cli.config import Dataset
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import bbox_file
from mapgpt_cli.errors import DataError, did_you_mean

DATASETS = Dataset.values()
BASE_SPLITS = ("train", "val_seen", "val_unseen", "test", "demo")
SUBSETS = {"r2r": ("72scenes",), "reverie": ("val_unseen_500",), "reverie-v2": ("val_unseen_500",)}
DEFAULT_SUBSET_SEED = 0


@dataclass(frozen=True)
class Episode:
    """One instruction to follow: where it starts, where it should end."""

    instr_id: str
    dataset: str
    scan: str
    path_id: str
    instruction: str  # the annotation's own text, whitespace included
    start_viewpoint: str
    start_heading_rad: float
    gt_path: tuple[str, ...]  # annotated path, start first; only the start for test splits
    target_obj_id: str | None = None  # REVERIE target object id
    goal_viewpoints: tuple[str, ...] = ()  # REVERIE: viewpoints from which the target is visible
    annotated_distance_m: float | None = None

    @property
    def goal_viewpoint(self) -> str:
        return self.gt_path[-1]

    @property
    def has_goal(self) -> bool:
        return len(self.gt_path) > 1 or bool(self.goal_viewpoints)


def split_file(data_dir: Path, dataset: str, split: str) -> Path:
    """Path of the annotation file behind a dataset's base split."""
    if dataset == "r2r":
        return data_dir / "R2R" / f"R2R_{split}.json"
    if dataset == "reverie":
        return data_dir / "REVERIE" / f"REVERIE_{split}.json"
    if dataset == "reverie-v2":
        return data_dir / "REVERIE" / "v2" / f"REVERIE_{split}.json"
    raise DataError(
        f"unknown dataset {dataset!r}{did_you_mean(dataset, DATASETS)}; choose one of {', '.join(DATASETS)}"
    )


def available_splits(dataset: str) -> tuple[str, ...]:
    if dataset not in DATASETS:
        raise DataError(
            f"unknown dataset {dataset!r}{did_you_mean(dataset, DATASETS)}; choose one of {', '.join(DATASETS)}"
        )
    return BASE_SPLITS + SUBSETS[dataset]


@lru_cache(maxsize=256)
def _target_viewpoints(data_dir: str, scan: str) -> dict[str, tuple[str, ...]]:
    """objId -> viewpoints from which that object is visible, for one scan.

    The official rule (REVERIE's `eval_release.py`, MapGPT's `load_obj2vps`): a viewpoint counts
    only when the object's entry there has a non-empty `visible_pos`; about a quarter of the
    entries of the real annotations are empty and do not make a goal.
    """
    path = bbox_file(Path(data_dir), scan)
    annotations = read_json(path, "object annotation file")
    if not isinstance(annotations, dict):
        raise DataError(f"object annotation file {path} must hold a JSON object keyed by viewpoint")
    seen: dict[str, list[str]] = defaultdict(list)
    for viewpoint, objects in annotations.items():
        if not isinstance(objects, dict):
            raise DataError(f"object annotation file {path}: entry of viewpoint {viewpoint} is not an object map")
        for obj_id, record in objects.items():
            if isinstance(record, dict) and record.get("visible_pos"):
                seen[str(obj_id)].append(viewpoint)
    return {obj: tuple(vps) for obj, vps in seen.items()}


def expand_records(records: list[dict[str, Any]], data_dir: Path, dataset: str, source: Path) -> list[Episode]:
    """One Episode per instruction of each annotation record, ids `<path_id>_<k>` (R2R) as the official loaders make."""
    episodes: list[Episode] = []
    for rec in records:
        try:
            scan = rec["scan"]
            path = tuple(rec["path"])
            instructions = rec["instructions"]
            heading = float(rec["heading"])
            goals: tuple[str, ...] = ()
            if dataset == "r2r":
                base_id, obj_id = str(rec["path_id"]), None
            else:
                base_id, obj_id = str(rec["id"]), str(rec["objId"])
                goals = _target_viewpoints(str(data_dir), scan).get(obj_id, ())
                if not goals:
                    raise DataError(
                        f"{source}: target object {obj_id} of episode {base_id} is visible from no viewpoint"
                    )
            if not path:
                raise DataError(f"{source}: episode {base_id} has an empty path")
            for k, text in enumerate(instructions):
                episodes.append(
                    Episode(
                        instr_id=f"{base_id}_{k}",
                        dataset=dataset,
                        scan=scan,
                        path_id=str(rec["path_id"]),
                        # As the annotation has it (R2R val_unseen's end in a space): the official code sends
                        # it so, and a prompt template says whether its wording strips it.
                        instruction=text,
                        start_viewpoint=path[0],
                        start_heading_rad=heading,
                        gt_path=path,
                        target_obj_id=obj_id,
                        goal_viewpoints=goals,
                        annotated_distance_m=float(rec["distance"]) if "distance" in rec else None,
                    )
                )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{source}: malformed episode record ({type(exc).__name__}: {exc})") from None
    return episodes


@lru_cache(maxsize=32)
def _load_base(data_dir: str, dataset: str, split: str) -> tuple[Episode, ...]:
    path = split_file(Path(data_dir), dataset, split)
    if not path.exists():
        hint = (
            " (the original REVERIE release has no train file; use --dataset reverie-v2)"
            if dataset == "reverie" and split == "train"
            else ""
        )
        raise DataError(f"split {split} of {dataset} is missing: {path} does not exist{hint}")
    records = read_json(path, "annotation file")
    if not isinstance(records, list):
        raise DataError(f"annotation file {path} must hold a JSON list of episodes")
    return tuple(expand_records(records, Path(data_dir), dataset, path))


def _sample_72scenes(data_dir: Path, seed: int) -> list[Episode]:
    """3 trajectories per scene over the 72 scenes of R2R train + val_unseen, one instruction each."""
    pool = list(_load_base(str(data_dir), "r2r", "train")) + list(_load_base(str(data_dir), "r2r", "val_unseen"))
    by_scan: dict[str, dict[str, list[Episode]]] = defaultdict(lambda: defaultdict(list))
    for ep in pool:
        by_scan[ep.scan][ep.path_id].append(ep)
    chosen: list[Episode] = []
    for scan in sorted(by_scan):
        rng = random.Random(f"72scenes:{seed}:{scan}")
        path_ids = sorted(by_scan[scan], key=int)
        picked = [rng.choice(by_scan[scan][pid]) for pid in rng.sample(path_ids, min(3, len(path_ids)))]
        # One scene (gZ6f7yhEvPG) has only 2 trajectories: top up with other instructions
        # of its trajectories so every scene contributes 3 episodes (216 in all).
        rest = [ep for pid in path_ids for ep in by_scan[scan][pid] if ep not in picked]
        picked += rng.sample(rest, 3 - len(picked)) if len(picked) < 3 else []
        chosen.extend(picked)
    return chosen


def _sample_reverie_500(data_dir: Path, dataset: str, seed: int) -> list[Episode]:
    pool = sorted(_load_base(str(data_dir), dataset, "val_unseen"), key=lambda e: e.instr_id)
    return sorted(random.Random(f"val_unseen_500:{seed}").sample(pool, 500), key=lambda e: e.instr_id)


def load_episodes(
    data_dir: Path, dataset: str = "r2r", split: str = "val_unseen", seed: int = DEFAULT_SUBSET_SEED
) -> list[Episode]:
    """All episodes of a split (or of a seeded evaluation subset), one per instruction."""
    splits = available_splits(dataset)
    if split not in splits:
        raise DataError(
            f"unknown split {split!r} for {dataset}{did_you_mean(split, splits)}; choose one of {', '.join(splits)}"
        )
    if split == "72scenes":
        return _sample_72scenes(data_dir, seed)
    if split == "val_unseen_500":
        return _sample_reverie_500(data_dir, dataset, seed)
    return list(_load_base(str(data_dir), dataset, split))


def select_episodes(episodes: list[Episode], ids: list[str] | None = None, limit: int | None = None) -> list[Episode]:
    """Pick episodes by instruction id (in the order given) and/or the first `limit` of them."""
    if ids:
        by_id = {ep.instr_id: ep for ep in episodes}
        missing = [i for i in ids if i not in by_id]
        if missing:
            raise DataError(
                f"unknown episode id(s) {', '.join(missing[:5])}"
                + (" ..." if len(missing) > 5 else "")
                + f" in this split of {len(episodes)} episodes; ids look like <path_id>_<k> (R2R) or <path_id>_<objId>_<k> (REVERIE)"
            )
        episodes = [by_id[i] for i in ids]
    if limit is not None:
        if limit <= 0:
            raise DataError(f"--limit must be a positive number, got {limit}")
        episodes = episodes[:limit]
    return episodes
