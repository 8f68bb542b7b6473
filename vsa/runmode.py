"""Run-mode switch shared by the book, the tests and the command line: the fast mode.

Book chapter: ``book/00_introduction.ipynb`` (how to run a chapter; the fast mode).

``VSA_FAST=1`` shortens the long closed-loop runs of the book chapters (the tests execute every
chapter this way); the same code runs on a shorter reference.
"""
from __future__ import annotations

from .fast.cache import env_flag


def fast_mode() -> bool:
    """``VSA_FAST`` parsed strictly (:func:`vsa.fast.cache.env_flag`): ``0``/``false`` off, a typo refused.

    Examples
    --------
    >>> import os
    >>> os.environ["VSA_FAST"] = "0"; fast_mode()
    False
    """
    return env_flag("VSA_FAST")
