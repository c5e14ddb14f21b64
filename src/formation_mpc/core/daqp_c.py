"""DAQP's C routine ``daqp_quadprog`` called from compiled code through ctypes.

The daqp wheel's extension module exports DAQP's C API. This module loads
``daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*)`` from it and calls it
from numba with the structs as buffers (problem and result as int64 words), so a QP is set up and solved in C
without a Python call. The struct layouts are those of DAQP 0.11 (``types.h``;
the daqp Python interface's ``daqp.pxd``)::

    DAQPProblem (80 bytes): int n @0, int m @4, int ms @8, double* H @16, f @24,
        A @32, bupper @40, blower @48, int* sense @56, int* break_points @64,
        int nh @72, int problem_type @76
    DAQPResult (64 bytes): double* x @0, double* lam @8, double fval @16,
        double soft_slack @24, int exitflag @32, int iter @36, int nodes @40,
        double solve_time @48, double setup_time @56
    DAQPSettings (136 bytes): double primal_tol @0, ..., int iter_limit @44, ...

A run solves thousands of QPs of one size, so :func:`workspace_buffer` sets up
one ``DAQPWorkspace`` (DAQP's ``setup_daqp_main``) for the largest QP a
controller's buffers hold, and :func:`solve_reusing` forms each QP's
least-distance problem in it (``daqp_update_ldp`` with every part marked new)
and solves it (``daqp_solve``): ``daqp_quadprog`` does the same but allocates
and frees its workspace, about a dozen buffers, at every call. The results are
those of ``daqp_quadprog`` bit for bit (tests replay logged QPs of both)::

    DAQPWorkspace: int n @8, int m @12, int ms @16, ..., DAQPSettings* settings @224

:func:`check_layout` verifies them when this module is imported: the default
settings read back where they should be, and a small QP solved through these
buffers matches ``daqp.solve``. A daqp whose layout differs is refused with an
``ImportError`` naming the version, never run on a misread struct.
"""

from __future__ import annotations

import ctypes
import sys

import numpy as np

from formation_mpc.core.jit import jit_available, njit_inline

VERIFIED_DAQP = ("0.11",)
PROBLEM_BYTES = 80
RESULT_BYTES = 64
SETTINGS_BYTES = 136

# the structs as little-endian int64 words: two int32 fields share a word, low half first
_P_SIZES, _P_MS = 0, 1  # int n @0 | int m @4; int ms @8
_P_H, _P_F, _P_A, _P_BU, _P_BL, _P_SENSE, _P_BREAK = 2, 3, 4, 5, 6, 7, 8  # pointers
_P_TAIL = 9  # int nh @72 | int problem_type @76
_R_X, _R_LAM = 0, 1  # pointers of DAQPResult
_R_FVAL = 2  # double fval @16 (read as float64)
_R_FLAG_ITER = 4  # int exitflag @32 | int iter @36
_S_PRIMAL_TOL = 0  # float64 slot of DAQPSettings
_S_CYCLE_TOL, _S_ITER_LIMIT = 10, 11  # int32 slots
WORKSPACE_WORDS = 64  # DAQPWorkspace is 328 bytes in daqp 0.11; 512 leave room
_W_SIZES, _W_MS, _W_SETTINGS = 1, 2, 28  # int n @8 | int m @12; int ms @16; DAQPSettings* @224
# our own words past the struct: its own address (a copy of the words, by pickle or deepcopy, has another
# and is not used: DAQP's pointers in it are the original's), then the largest n and m it was set up for
_W_SELF = WORKSPACE_WORDS - 3
_W_CAPACITY = WORKSPACE_WORDS - 2
# daqp_update_ldp's mask (constants.h): Rinv, M, v, d and sense new, as a fresh setup_daqp_main forms them,
# with daqp_quadprog's unconstrained check and equality elimination
_UPDATE_ALL = 1 | 2 | 4 | 8 | 16 | 64 | 128
_SETUP_MASK = 64 | 128
# a least-distance problem formed outside DAQP: M, d and sense new (the caller checks the unconstrained one)
_LDP_MASK = 2 | 8 | 16
_ACTIVE, _LOWER = 1, 2  # constraint states of DAQP's sense (constants.h)
NO_LEAST_DISTANCE_WORKSPACE = -102
""":func:`solve_least_distance`'s flag when its workspace cannot take the problem (nothing was solved)."""


def _library() -> ctypes.CDLL:
    """The daqp extension module as a C library, its symbols also made visible to compiled code."""
    import daqp

    try:  # compiled callers link ``daqp_quadprog`` by name, so numba can cache them on disk
        import llvmlite.binding

        llvmlite.binding.load_library_permanently(daqp.__file__)
    except ImportError:  # no numba: the kernels run interpreted, through ctypes
        pass
    return ctypes.CDLL(daqp.__file__)


def _external(name: str, returns: str, arguments: tuple[str, ...]):  # noqa: ANN202 - numba or ctypes
    """DAQP's C function ``name`` as numba links it (by symbol name), or as a ctypes function when
    the kernels run as Python (numba missing, or its JIT off: ``NUMBA_DISABLE_JIT=1``).

    ``returns`` and ``arguments`` are ``"void"``, ``"int"`` (int32) or ``"ptr"``;
    pointers are passed as pointer-sized integers (``intp``), which every
    64-bit ABI passes exactly like pointers. (Python cannot call numba's
    external function: calling it only builds a signature, and the C code never runs.)
    """
    if not jit_available():
        c_types = {"void": None, "int": ctypes.c_int32, "ptr": ctypes.c_void_p}
        fn = getattr(_LIB, name)
        fn.argtypes = [c_types[a] for a in arguments]
        fn.restype = c_types[returns]
        return fn
    from numba import types

    nb_types = {"void": types.void, "int": types.int32, "ptr": types.intp}
    return types.ExternalFunction(name, nb_types[returns](*(nb_types[a] for a in arguments)))


_LIB = _library()
_quadprog = _external("daqp_quadprog", "void", ("ptr", "ptr", "ptr"))
_update_ldp = _external("daqp_update_ldp", "int", ("int", "ptr", "ptr"))
_solve = _external("daqp_solve", "void", ("ptr", "ptr"))
_default_settings = _LIB.daqp_default_settings
_default_settings.argtypes = [ctypes.c_void_p]
_default_settings.restype = None
_setup_main = _LIB.setup_daqp_main  # (problem, workspace, setup_time, mask), from Python only
_setup_main.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
_setup_main.restype = ctypes.c_int


def settings_buffer(primal_tol: float = 1e-9, iter_limit: int = 1000) -> np.ndarray:
    """DAQP's default settings as a byte buffer, with ``primal_tol`` and ``iter_limit`` set."""
    buf = np.zeros(SETTINGS_BYTES, dtype=np.uint8)
    _default_settings(buf.ctypes.data)
    buf.view(np.float64)[_S_PRIMAL_TOL] = primal_tol
    buf.view(np.int32)[_S_ITER_LIMIT] = iter_limit
    return buf


def struct_buffers() -> tuple[np.ndarray, np.ndarray]:
    """Zeroed ``DAQPProblem`` and ``DAQPResult`` buffers, as int64 words (little-endian)."""
    return np.zeros(PROBLEM_BYTES // 8, dtype=np.int64), np.zeros(RESULT_BYTES // 8, dtype=np.int64)


def _release(buffer: ctypes.Array, settings: np.ndarray) -> None:
    """Free what ``setup_daqp_main`` allocated in the workspace ``buffer`` (not the caller's settings)."""
    words = np.frombuffer(buffer, dtype=np.int64)
    if words[_W_CAPACITY] == 0:
        return
    words[_W_SELF:] = 0  # a kernel that still holds the buffer falls back to daqp_quadprog
    words[_W_SETTINGS] = 0  # the settings are ours: DAQP frees only those it allocated
    address = ctypes.addressof(buffer)
    _LIB.free_daqp_workspace(ctypes.c_void_p(address))
    _LIB.free_daqp_ldp(ctypes.c_void_p(address))


def workspace_buffer(n: int, m: int, settings: np.ndarray, least_distance: bool = False) -> np.ndarray:
    """A ``DAQPWorkspace`` set up for QPs of up to ``n`` variables (all simple bounds) and ``m`` constraints.

    Returns its words (int64); :func:`solve_reusing` forms and solves a QP in
    it. DAQP's memory is freed when the returned array is collected; ``settings``
    (:func:`settings_buffer`) is the workspace's and is kept alive with it.

    With ``least_distance`` the workspace is set up without ``H`` and ``f``
    (DAQP's least-distance problem itself: ``min 0.5 |z|^2``, ``m`` general rows, no
    simple bounds), for :func:`solve_least_distance`.
    """
    import weakref

    if n < 1 or m < n:
        raise ValueError(f"a DAQP workspace needs n >= 1 variables and m >= n constraints, not n={n}, m={m}")
    buffer = ctypes.create_string_buffer(WORKSPACE_WORDS * 8)
    words = np.frombuffer(buffer, dtype=np.int64)
    # a positive-definite placeholder of the largest size: every later update forms the LDP anew
    H, f = np.eye(n).ravel(), np.zeros(n)
    A = np.zeros(m * n if least_distance else (m - n) * n)
    if least_distance:  # the identity in the first n rows
        A[: n * n : n + 1] = 1.0
    bupper, blower = np.ones(m), -np.ones(m)
    sense = np.zeros(m, dtype=np.int32)
    ms = 0 if least_distance else n
    problem, _result = struct_buffers()
    problem[_P_SIZES] = n | (m << 32)
    problem[_P_MS] = ms
    for slot, array in ((_P_H, H), (_P_F, f), (_P_A, A), (_P_BU, bupper), (_P_BL, blower), (_P_SENSE, sense)):
        problem[slot] = 0 if least_distance and slot in (_P_H, _P_F) else array.ctypes.data
    words[_W_SETTINGS] = settings.ctypes.data  # DAQP keeps a settings pointer it did not allocate
    flag = _setup_main(problem.ctypes.data, ctypes.addressof(buffer), None, _SETUP_MASK)
    read_back = (words[_W_SIZES] & 0xFFFFFFFF, words[_W_SIZES] >> 32, words[_W_MS] & 0xFFFFFFFF)
    if flag < 0 or read_back != (n, m, ms):
        raise RuntimeError(f"daqp's workspace for {n} variables and {m} constraints: setup flag {flag}")
    words[_W_SELF] = words.ctypes.data
    words[_W_CAPACITY], words[_W_CAPACITY + 1] = n, m
    weakref.finalize(words, _release, buffer, settings)
    return words


@njit_inline
def _fill(qp: tuple, sizes: tuple, raw: tuple) -> None:
    """Point DAQP's problem and result structs at ``qp``'s arrays (see :func:`quadprog`)."""
    H, f, A, bupper, blower, sense, x, lam = qp
    n, m, ms = sizes
    problem, result = raw[0], raw[1]
    problem[_P_SIZES] = n | (m << 32)
    problem[_P_MS] = ms
    problem[_P_H] = H.ctypes.data
    problem[_P_F] = f.ctypes.data
    problem[_P_A] = A.ctypes.data
    problem[_P_BU] = bupper.ctypes.data
    problem[_P_BL] = blower.ctypes.data
    problem[_P_SENSE] = sense.ctypes.data
    problem[_P_BREAK] = 0
    problem[_P_TAIL] = 0
    result[_R_X] = x.ctypes.data
    result[_R_LAM] = lam.ctypes.data


@njit_inline
def _flag_and_iterations(result: np.ndarray) -> tuple[int, int]:
    word = result[_R_FLAG_ITER]
    flag = word & 0xFFFFFFFF
    if flag >= 0x80000000:  # a negative int32
        flag -= 0x100000000
    return flag, (word >> 32) & 0xFFFFFFFF


@njit_inline
def solve_reusing(qp: tuple, sizes: tuple, raw: tuple, work: np.ndarray) -> tuple[int, int]:
    """:func:`quadprog` in the set-up workspace ``work`` (:func:`workspace_buffer`) when the QP fits it.

    These go to ``daqp_quadprog`` instead: a QP with more variables or
    constraints than ``work`` was set up for, or with fewer simple bounds than
    variables; one with an equality (a constraint whose bounds are equal:
    DAQP would allocate for their elimination in the workspace); and any QP
    when ``work`` is a copy of the set-up words (pickled or deep-copied) or was
    released.
    """
    n, m, ms = sizes
    if ms != n or n > work[_W_CAPACITY] or m > work[_W_CAPACITY + 1] or work[_W_SELF] != work.ctypes.data:
        return quadprog(qp, sizes, raw)
    bupper, blower = qp[3], qp[4]
    for i in range(m):
        if bupper[i] == blower[i]:
            return quadprog(qp, sizes, raw)
    problem, result = raw[0], raw[1]
    qp[5][:m] = 0  # a cold start
    _fill(qp, sizes, raw)
    flag = _update_ldp(_UPDATE_ALL, work.ctypes.data, problem.ctypes.data)
    if flag < 0:  # daqp_quadprog reports a failed setup as its exit flag
        return flag, 0
    _solve(result.ctypes.data, work.ctypes.data)
    return _flag_and_iterations(result)


@njit_inline
def solve_least_distance(ldp: tuple, sizes: tuple, raw: tuple, work: np.ndarray) -> tuple[int, int]:
    """Solve DAQP's least-distance problem ``min 0.5 |z|^2`` s.t. ``d_lower <= M z <= d_upper`` in ``work``.

    ``ldp = (M (>= m*n,), d_upper, d_lower (>= m,), sense (int32, >= m), z (>= n,), lam (>= m,))``;
    ``sense`` is the working set DAQP starts from (:func:`warm_start_sense`; zeros: a cold start),
    ``sizes = (n, m)``, ``raw = (problem, result, settings)``; ``work`` is a workspace set up with
    ``least_distance`` (:func:`workspace_buffer`), which DAQP reads as the least-distance problem it
    forms from a QP (no ``R^-1``, no ``v``). Returns DAQP's exit flag and iterations, or
    ``(-102, 0)`` when ``work`` cannot take the problem (too large, a copy, released: nothing solved).
    """
    M, d_upper, d_lower, sense, z, lam = ldp
    n, m = sizes
    if n > work[_W_CAPACITY] or m > work[_W_CAPACITY + 1] or work[_W_SELF] != work.ctypes.data:
        return NO_LEAST_DISTANCE_WORKSPACE, 0
    problem, result = raw[0], raw[1]
    _fill((M, M, M, d_upper, d_lower, sense, z, lam), (n, m, 0), raw)
    problem[_P_H] = 0
    problem[_P_F] = 0
    flag = _update_ldp(_LDP_MASK, work.ctypes.data, problem.ctypes.data)
    if flag < 0:
        return flag, 0
    _solve(result.ctypes.data, work.ctypes.data)
    return _flag_and_iterations(result)


@njit_inline
def warm_start_sense(lam: np.ndarray, sense: np.ndarray, rows: int, m: int) -> None:
    """Start DAQP's working set from the multipliers ``lam`` of an earlier solve: the first ``rows`` of
    ``sense[:m]`` active where their multiplier is nonzero (at the lower bound where it is negative,
    DAQP's sign), the rest inactive. Only a starting point: DAQP adds and drops constraints from
    there, and the optimum of a strictly convex QP is the same from any start."""
    for i in range(m):
        sense[i] = 0
    for i in range(min(rows, m)):
        if lam[i] > 0.0:
            sense[i] = _ACTIVE
        elif lam[i] < 0.0:
            sense[i] = _ACTIVE | _LOWER


@njit_inline
def quadprog(qp: tuple, sizes: tuple, raw: tuple) -> tuple[int, int]:
    """Solve ``min 0.5 x'Hx + f'x`` s.t. ``blower <= [x[:ms]; A x] <= bupper`` with DAQP's C code.

    Parameters
    ----------
    qp : tuple
        ``(H (>= n*n,), f (>= n,), A (>= (m - ms)*n,), bupper, blower (>= m,),
        sense (int32, >= m), x (>= n,), lam (>= m,))``, all C-contiguous and
        row-major; ``x`` and ``lam`` receive the solution and multipliers.
        ``sense`` is reset to 0 (a cold start) before the solve.
    sizes : tuple of int
        ``(n, m, ms)``.
    raw : tuple
        ``(problem, result, settings)``: the structs' buffers (:func:`struct_buffers`,
        int64 words; :func:`settings_buffer`, bytes).

    Returns
    -------
    (int, int)
        DAQP's exit flag (1 optimal, 2 soft optimal, < 0 failure) and its iterations.
    """
    problem, result, settings = raw[0], raw[1], raw[2]
    qp[5][: sizes[1]] = 0  # a cold start
    _fill(qp, sizes, raw)
    _quadprog(result.ctypes.data, problem.ctypes.data, settings.ctypes.data)
    return _flag_and_iterations(result)


def _least_distance_agrees(raw: tuple) -> bool:
    """Whether :func:`solve_least_distance` gives ``daqp.solve``'s solution of a small least-distance problem
    (``min 0.5 |z|^2`` s.t. ``z0 + z1 >= 1``, ``z0 <= 0.2``: ``z = (0.2, 0.8)``, both rows active)."""
    import daqp

    M = np.array([[1.0, 1.0], [1.0, 0.0]])
    upper, lower = np.array([1e30, 0.2]), np.array([1.0, -1e30])
    want, _fval, flag, _ = daqp.solve(np.eye(2), np.zeros(2), M, upper, lower, np.zeros(2, dtype=np.int32))
    z, lam = np.zeros(2), np.zeros(2)
    try:
        work = workspace_buffer(3, 4, raw[2], least_distance=True)
        ldp = (M.ravel(), upper, lower, np.zeros(2, dtype=np.int32), z, lam)
        got, _ = solve_least_distance(ldp, (2, 2), raw, work)
    except RuntimeError:
        return False
    closed_form = np.allclose(z, [0.2, 0.8], rtol=0, atol=1e-12)
    return got == flag == 1 and closed_form and np.allclose(z, want, rtol=0, atol=1e-12)


def check_layout() -> None:
    """Verify the struct layouts against this daqp; raise ImportError when they do not hold."""
    import daqp

    version = getattr(daqp, "__version__", None)
    if version is None:
        from importlib.metadata import version as dist_version

        version = dist_version("daqp")
    defaults = daqp.Model().settings if hasattr(daqp, "Model") else None
    buf = np.zeros(SETTINGS_BYTES, dtype=np.uint8)
    _default_settings(buf.ctypes.data)
    problems = []
    if defaults is not None:
        if buf.view(np.float64)[_S_PRIMAL_TOL] != defaults["primal_tol"]:
            problems.append("primal_tol")
        if buf.view(np.int32)[_S_ITER_LIMIT] != defaults["iter_limit"]:
            problems.append("iter_limit")
        if buf.view(np.int32)[_S_CYCLE_TOL] != defaults["cycle_tol"]:
            problems.append("cycle_tol")
    # a small QP with simple bounds, one general row and an active constraint
    H = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 3.0]])
    f = np.array([1.0, -2.0, 3.0])
    A = np.array([[1.0, 1.0, 1.0]])
    bu = np.array([0.3, 10.0, 10.0, 0.5])
    bl = np.array([-10.0, -10.0, -10.0, -0.5])
    want, fval, flag, _ = daqp.solve(H, f, A, bu, bl, np.zeros(4, dtype=np.int32))
    x, lam = np.zeros(3), np.zeros(4)
    problem, result = struct_buffers()
    got_flag, _ = quadprog(
        (H.ravel(), f, A.ravel(), bu, bl, np.zeros(4, dtype=np.int32), x, lam), (3, 4, 3),
        (problem, result, settings_buffer(1e-9, 1000)),
    )
    if sys.byteorder != "little":
        problems.append("byte order (the structs are written as little-endian words)")
    if got_flag != flag or not np.allclose(x, want, rtol=0, atol=1e-12):
        problems.append("DAQPProblem/DAQPResult")
    if abs(result.view(np.float64)[_R_FVAL] - fval) > 1e-12:
        problems.append("DAQPResult.fval")
    if not problems:  # the same QP in a workspace set up for a larger one gives the same bits
        reused, lam = np.zeros(3), np.zeros(4)
        try:
            work = workspace_buffer(6, 10, settings_buffer(1e-9, 1000))
            reused_flag, _ = solve_reusing(
                (H.ravel(), f, A.ravel(), bu, bl, np.zeros(4, dtype=np.int32), reused, lam), (3, 4, 3),
                (problem, result, settings_buffer(1e-9, 1000)), work,
            )
        except RuntimeError:
            reused_flag = None
        if reused_flag != got_flag or not np.array_equal(reused, x):
            problems.append("DAQPWorkspace")
        if not _least_distance_agrees((problem, result, settings_buffer(1e-9, 1000))):
            problems.append("DAQPWorkspace set up without H and f")
    if problems:
        raise ImportError(
            f"daqp {version}: its C structs do not have the layout formation-mpc was verified against "
            f"(daqp {', '.join(VERIFIED_DAQP)}; mismatch in {', '.join(problems)}); "
            f'install a verified version: pip install "daqp>=0.11,<0.12"'
        )


check_layout()
