"""Imported by the worker pool's fork server (multiprocessing's ``forkserver`` context, see
service.workers.pool.SupervisedProcessPool) before it forks a worker: importing it loads the
renderer and every compiled kernel into the server (service.workers.tasks.preload_kernels), so
that each worker forked from it starts with them loaded."""

from service.workers.tasks import preload_kernels

preload_kernels()
