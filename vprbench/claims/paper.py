"""What the paper states, as the claims test it: the claims' wording, its Tables 4 and 5,
and where the runs (the shipped CPU-sized protocols and their ``paper`` profiles) differ
from the paper's setup."""

from __future__ import annotations

from typing import Any

#: The paper's proposed fine-stage loss (Table 5's best).
PROPOSED_FINE = "CV_TL->LT"
#: Claim text and the experiment whose records test it, in the paper's order.
CLAIMS = (
    ("the curricula are best on the coarse stage (Table 4)", "losses"),
    (f"{PROPOSED_FINE} is best on the fine stage (Table 5)", "losses"),
    ("fine-tuned hierarchical beats the single-step baseline under every condition", "losses"),
    ("fine-tuned models degrade less under noise, occlusion and blur", "robustness"),
    ("Experiment 3: fine-tuning gains in every environment", "environments"),
    (
        "near-invariance to the training-set size from 200 images on (Figure 5: "
        "'near-total invariance ... for sets with 200 or more images')",
        "train_size",
    ),
)
#: "About 200" (Sec. 4.2): sizes from here on are claimed to score alike.
INVARIANT_FROM = 200
#: How far apart (points) two training-set sizes >= 200 may score and still be "near
#: invariant". The paper gives no number (its Figure 5 is not in the source); 1 point is
#: this project's reading of "near-total", about the spread of Table 4's losses.
SIZE_TOLERANCE = 1.0

#: Table 4, room retrieval accuracy (%), average over cloudy / night / sunny.
TABLE4_AVERAGE = {
    "TL": 97.46, "LE": 97.39, "LT": 97.50, "SH": 97.30, "BH": 97.45, "CL": 97.19,
    "AL": 97.28, "CV_TL->LT": 97.58, "CV_TL->BH": 97.72, "CV_LT->BH": 97.64,
}  # fmt: skip
#: Table 5, Recall@1 (%) at 0.5 m: cloudy, night, sunny, average ("none": the baseline).
TABLE5 = {
    "TL": (91.91, 94.16, 83.07, 89.71),
    "LE": (92.45, 94.50, 83.92, 90.29),
    "LT": (92.14, 95.09, 85.48, 90.90),
    "SH": (93.29, 94.68, 84.77, 90.91),
    "BH": (91.75, 94.27, 81.03, 89.02),
    "CL": (92.91, 94.50, 84.67, 90.69),
    "AL": (92.18, 94.31, 81.08, 89.19),
    "CV_TL->LT": (93.14, 94.87, 85.71, 91.24),
    "CV_TL->BH": (93.29, 94.57, 83.35, 90.40),
    "CV_LT->BH": (92.41, 94.64, 84.96, 90.67),
    "none": (92.22, 93.02, 81.41, 88.88),
}
_CONDITION = {"cloudy": 0, "night": 1, "sunny": 2, "average": 3}


def coarse_effect(mine: str, other: str) -> float | None:
    """The paper's Table 4 margin (points, average) of ``mine`` over ``other``."""
    if mine in TABLE4_AVERAGE and other in TABLE4_AVERAGE:
        return round(TABLE4_AVERAGE[mine] - TABLE4_AVERAGE[other], 2)
    return None


def fine_effect(mine: str, other: str, condition: str = "average") -> float | None:
    """The paper's Table 5 margin (points) of ``mine`` over ``other`` ("none": baseline)."""
    at = _CONDITION.get(condition)
    if at is None or mine not in TABLE5 or other not in TABLE5:
        return None
    return round(TABLE5[mine][at] - TABLE5[other][at], 2)


def settings_note(manifest: dict[str, Any]) -> str:
    """Which of a run's settings are not the paper's, in one sentence (from its manifest)."""
    protocol = manifest.get("protocol") or {}
    parts = []
    names = list(dict.fromkeys(_describer_names(protocol.get("describers") or [])))
    if names and names != ["eigenplaces-vgg16"]:
        parts.append(f"backbone {', '.join(map(str, names))} (paper: EigenPlaces VGG16)")
    dataset = protocol.get("dataset") or {}
    params = dataset.get("params") or {}
    if "height" in params and "width" in params:
        parts.append(f"images {params['height']}x{params['width']} (the paper states no size)")
    if dataset.get("adapter") == "synthetic":
        parts.append("the synthetic world (paper: COLD FR-A and others)")
    training = protocol.get("training") or {}
    stages = {s: training.get(s) or {} for s in ("coarse", "fine")}
    triplets = _per_stage(stages, "triplets", 50000, "{:,}")
    if triplets:
        parts.append(f"{triplets} triplets per network (paper: 50,000)")
    rate = _per_stage(stages, "lr", 0.001, "{:g}")
    if rate:
        parts.append(f"learning rate {rate} (paper: 0.001)")
    frozen = _per_stage(stages, "freeze", 0, "{}")
    if frozen:
        parts.append(f"the first {frozen} backbone units frozen (paper: all trained)")
    profile = manifest.get("profile")
    which = f"profile {profile}" if profile else "the protocol's defaults"
    return f"{which}: " + ("; ".join(parts) if parts else "the paper's settings") + "."


def _per_stage(stages: dict[str, dict[str, Any]], key: str, papers: Any, form: str) -> str:
    """A training setting that is not the paper's: its value when both stages share it,
    else "coarse X / fine Y"; "" when every stage has the paper's (or none says)."""
    values = {s: conf[key] for s, conf in stages.items() if conf.get(key) is not None}
    if all(v == papers for v in values.values()):
        return ""
    if len(set(values.values())) == 1:
        return form.format(next(iter(values.values())))
    return " / ".join(f"{s} {form.format(v)}" for s, v in values.items())


def _describer_names(describers: list[Any]) -> list[str]:
    """The model names of a protocol's describers (a name, or per-stage entries)."""
    names = []
    for entry in describers:
        if isinstance(entry, str):
            names.append(entry)
        elif isinstance(entry, dict):
            stages = [entry.get(s) for s in ("coarse", "fine") if isinstance(entry.get(s), dict)]
            names += [str(s.get("name")) for s in stages] or [str(entry.get("name", "?"))]
    return names


#: What every ``paper`` profile of the shipped experiment protocols still does not copy.
PAPER_PROFILE_NOTE = (
    "The experiment protocols' `paper` profile (`--profile paper`) trains 50,000 triplets "
    "per network with all layers at 128x512, but is still not the paper's setup: the "
    "backbone is EfficientNet-Lite0 with ImageNet weights (the paper fine-tunes "
    "EigenPlaces VGG16, whose weights are not available offline), the images are the "
    "synthetic world's (not COLD), and 128x512 is this project's choice (the paper states "
    "no image size)."
)
