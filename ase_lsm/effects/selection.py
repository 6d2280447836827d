"""Particle selections: effects act on groups given by ASE tags (``atoms.get_tags()``).

``tags=None`` selects every particle. A pair effect acts on a pair when both particles'
tags are selected; ``ElasticBond(within=...)`` bonds only pairs whose two particles
carry the same selected tag (e.g. two plates tagged 1 and 2 are bonded internally but
not to each other).
"""
import numpy as np


def as_tags(tags, name):
    """Normalise a tag selection to a sorted tuple of ints (or None)."""
    if tags is None:
        return None
    if np.isscalar(tags):
        tags = (tags,)
    try:
        out = tuple(sorted({int(t) for t in tags}))
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be None or integer tags, got {tags!r}") from None
    if not out:
        raise ValueError(f"{name} is an empty selection; use None for all particles")
    return out


def mask_of(tags, atom_tags):
    """Boolean mask of the selected particles."""
    if tags is None:
        return np.ones(len(atom_tags), dtype=np.bool_)
    return np.isin(atom_tags, np.asarray(tags))


def overlap(a, b):
    """Do two selections share a tag (None = everything)?"""
    if a is None or b is None:
        return True
    return bool(set(a) & set(b))
