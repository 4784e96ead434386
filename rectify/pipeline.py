"""Temporary alias of :mod:`rectify.jobs` while callers move."""

from rectify.jobs import *  # noqa: F403
from rectify.jobs import __all__  # noqa: F401
