"""Particle selections: effects act on groups given by ASE tags (``atoms.get_tags()``).

``tags=None`` selects every particle. A pair effect acts on a pair when both particles'
tags are selected; ``ElasticBond(within=...)`` bonds only pairs whose two particles
carry the same selected tag (e.g. two plates tagged 1 and 2 are bonded internally but
not to each other).

Tags are non-negative integers: a selection is an int or an iterable of ints (Python
or numpy integers, or floats with an integral value such as ``2.0``); ``1.5``, ``-1``,
NaN, booleans and strings are refused with a message naming the parameter.
:func:`integer` is the same check for any integer parameter (grid sizes, step counts).
"""
import numbers

import numpy as np


def integer(name, value, minimum=None, fix=""):
    """``value`` as a Python int: an integer (Python or numpy) or an integral float.

    Raises TypeError for a non-number (str, None, bool, array), ValueError for a
    non-integral, non-finite or (with ``minimum``) too small value; the message names
    ``name``, the value and ``fix`` (what to pass instead).
    """
    hint = f"; {fix}" if fix else ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be an integer, got {value!r} "
                        f"({type(value).__name__}){hint}")
    if isinstance(value, numbers.Integral):
        out = int(value)
    else:
        f = float(value)
        if not np.isfinite(f) or f != np.floor(f):
            raise ValueError(f"{name} must be an integer, got {value!r}{hint}")
        out = int(f)
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}{hint}")
    return out


def as_tags(tags, name):
    """Normalise a tag selection to a sorted tuple of ints (or None)."""
    if tags is None:
        return None
    fix = (f"tags are the non-negative integers of atoms.get_tags(); pass one tag or "
           f"a tuple of them, e.g. {name.rsplit('.', 1)[-1]}=(1, 2)")
    if isinstance(tags, (str, bytes)):
        raise TypeError(f"{name} must be None or integer tags, got {tags!r}; {fix}")
    given = tags
    if np.ndim(tags) == 0:
        tags = (tags.item() if isinstance(tags, np.ndarray) else tags,)
    try:
        items = list(tags)
    except TypeError:
        raise TypeError(f"{name} must be None or integer tags, got {given!r}; "
                        f"{fix}") from None
    out = set()
    for t in items:
        try:
            out.add(integer(f"{name}: tag", t, minimum=0))
        except (TypeError, ValueError) as err:
            raise type(err)(f"{err} in {name}={given!r}; {fix}") from None
    if not out:
        raise ValueError(f"{name} is an empty selection; use None for all particles")
    return tuple(sorted(out))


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
