"""servelib: the reproducible artifact of Youn, "Deterministic Reconstruction of Tennis Serve
Mechanics".

The pipeline runs one way, ball -> racket -> body, and imports follow the floors of
CONTRIBUTING.md (a module imports only lower floors):

``params`` / ``errors`` / ``io`` (data/**/*.toml) -> ``aero`` / ``court`` / ``impact`` /
``kinematics`` (the chains of data/chains/) -> ``ik`` / ``trajectory`` / ``hipdrive`` / ``dynamics`` /
``anatomy`` / ``body`` / ``urdf`` / ``laws`` -> ``pipeline`` -> artifact
writers (``figures``, ``tables``, ``recording``, ``ledger``; ``artifacts`` writes them all and runs
``servelib reproduce``; ``serve`` designs one serve for any player, ``servelib serve``) -> ``cli``.

Conventions used everywhere unless a docstring says otherwise: SI units, angles in radians inside
the library (degrees only where the paper uses degrees: data files, tables, figures), joint vectors
``q`` of shape ``(..., n_joints)`` in the chain's joint-number order (on the paper's chain
``paper12``: theta_1..theta_12), samples on the leading axes.

:func:`design` designs one serve for any player on any chain (``servelib serve``).
"""

from servelib.errors import DataFileError, InputError, ServelibError, SolverError

__version__ = "0.1.0"

__all__ = ["ServelibError", "InputError", "DataFileError", "SolverError", "design", "__version__"]


def design(request, out, **options):
    """Design one serve and write its set into the folder ``out``: :func:`servelib.serve.design`.

    ``request``: a :class:`servelib.serve.ServeRequest`, a dict of its tables (``ball``, ``aim``,
    ``contact``, ``player``, ``model`` with ``chain``, ``law``, ``T``, ``label``; README.md, "Design
    a serve") or the path of a request TOML file. ``options``: ``figures``, ``recording``, ``pdf``, ``cross_check``,
    ``progress``. Returns the :class:`servelib.serve.Design`; an impossible request raises
    :class:`InputError` or :class:`SolverError` naming the input and writes nothing.
    """
    import os

    from servelib import serve

    if isinstance(request, dict):
        request = serve.ServeRequest.from_dict(request)
    elif isinstance(request, (str, os.PathLike)):
        request = serve.ServeRequest.from_toml(request)
    elif not isinstance(request, serve.ServeRequest):
        raise InputError(f"request must be a ServeRequest, a dict of request tables or a TOML path, "
                         f"got {type(request).__name__}")
    return serve.design(request, out, **options)
