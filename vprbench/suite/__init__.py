"""VPR-C, a pinned corruption suite for panoramic place recognition (version ``vprc-1``).

Like ImageNet-C (Hendrycks & Dietterich 2019): a fixed set of corruption types, each at
five severities whose parameter values are fixed here and never change within a suite
version; a new set of values is a new version. Types come from albumentations where it
has the transform (applied with p = 1 and reseeded per image by the harness, see
:mod:`vprbench.perturb.albu`) and from vprbench's own panorama effects. Each type is the
perturbation ``vprc.<type>`` (level = severity 1-5, 0 the clean image, queries only by
default: the map is the clean database a robot has already built).

Values that are sizes are fractions of the image (``rel.`` in :data:`CORRUPTIONS`, given
in pixels at :data:`REFERENCE_SHAPE`, 32x128), so the suite means the same at any working
resolution.

What the version pins. ``vprc-1`` pins the types and their values. The reference errors
that normalise CE are pinned by the world they were computed on, :data:`SUITE_WORLD`
(``protocols/vprc.yaml``'s dataset): its fingerprint (environment spec, world parameters,
renderer version) is stored with the numbers in ``vprbench/perturb/vprc-1-reference.json``
(sealed by its ``.sha256`` sidecar). When the
renderer changes, the reference is regenerated (``python -m vprbench.suite.reference``):
the suite version stays, the fingerprint changes, so CE numbers are quoted with both
(``vprc-1``, reference world ``<first 12 hex digits>``). A run on another world reports
mRR but no CE; a suite run on the suite world whose reference is stale says so loudly
(:func:`vprbench.perturb.vprc_reference.reference_problem`).

Where it lives. The types and their perturbations are a perturbation family,
:mod:`vprbench.perturb.vprc`, and the pinned reference's data
:mod:`vprbench.perturb.vprc_reference`; their names are re-exported here. This package
holds what runs protocols: the reference's regeneration (:mod:`vprbench.suite.reference`)
and the export of perturbed query sets (:mod:`vprbench.suite.export`).

    >>> from vprbench.suite import CORRUPTIONS
    >>> CORRUPTIONS["jpeg"].values
    (60, 40, 25, 15, 8)
"""

from vprbench.perturb.vprc import (
    CORRUPTIONS,
    PREFIX,
    REFERENCE_SHAPE,
    SEVERITIES,
    SUITE,
    SUITE_PERTURBATIONS,
    SUITE_WORLD,
    Builder,
    Corruption,
    SuiteCorruption,
    print_suite,
    suite_axes,
    suite_table,
)

__all__ = [
    "CORRUPTIONS",
    "PREFIX",
    "REFERENCE_SHAPE",
    "SEVERITIES",
    "SUITE",
    "SUITE_PERTURBATIONS",
    "SUITE_WORLD",
    "Builder",
    "Corruption",
    "SuiteCorruption",
    "print_suite",
    "suite_axes",
    "suite_table",
]
