"""Folder jobs: every image of a folder tree, in local processes or on a Dask cluster.

Conventions of :mod:`rectify.jobs`. The rules of discovery, output paths, the summary,
resuming and interruption: ``docs/batch.md``.

Names are imported on first use, so that :mod:`rectify.batch.workers` (standard library
only) starts the fork server before numpy and OpenCV are imported.
"""

import importlib

_EXPORTS = {
    "BatchSpec": "spec", "BatchPlan": "plan", "IMAGE_SUFFIXES": "plan", "discover": "plan",
    "plan_batch": "plan", "Job": "job", "run_job": "job", "Record": "records",
    "SUMMARY_NAME": "records", "default_workers": "runners", "LOCK_NAME": "coordinator",
    "BatchProgress": "coordinator", "BatchResult": "coordinator",
    "BatchInterrupted": "coordinator", "run_batch": "coordinator",
}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'rectify.batch' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"rectify.batch.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value
