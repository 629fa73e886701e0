"""Thread settings shared by the numerical kernels."""

from __future__ import annotations

from threadpoolctl import ThreadpoolController

_CONTROLLER = []  # one ThreadpoolController, made on first use: finding the libraries costs ms


def one_blas_thread():
    """Context in which BLAS runs on one thread.

    The triangulators' products are thin (a few columns against ~10^5 rows): extra BLAS
    threads do not speed them up, and OpenBLAS threads spin on a core for a while after each
    parallel call, slowing whatever runs next.

    Returns
    -------
    context : context manager
        Restores the previous BLAS thread counts on exit.
    """
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")
