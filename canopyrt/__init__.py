"""canopyrt: Monte Carlo photon tracing in plant canopies with fitted leaf BSDFs."""

__version__ = "0.1.0"


def load_scene(path_or_dict, base_dir=None, variant=None):
    """Read and validate a scene file or dict: see :func:`canopyrt.config.load_scene`."""
    from .config import load_scene as _load
    return _load(path_or_dict, base_dir, variant)


def run(scene, photons=None, seed=None, threads=None, batch_size=None, progress=True, variant=None,
        **cluster_and_checkpoints):
    """Trace a scene (path, dict or Scene) and return the result Dataset: see
    :func:`canopyrt.trace.run.run` (also for ``scheduler``, ``dask_workers``, ``checkpoint``,
    ``checkpoint_every``, ``resume``, ``allow_big``, ``target`` and ``workspace``)."""
    from .trace.run import run as _run
    return _run(scene, photons=photons, seed=seed, threads=threads, batch_size=batch_size,
                progress=progress, variant=variant, **cluster_and_checkpoints)
