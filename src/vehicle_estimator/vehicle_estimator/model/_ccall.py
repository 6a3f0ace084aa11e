"""Calling a generated linearisation (``model/native.py``) from compiled code by its address.

The address is an ordinary int64 argument, so nothing of the loaded library is baked into the
compiled caller and numba's on-disk cache of the filter stays valid across processes (a ctypes
function object used as a global would embed its address and refuse caching).
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

#: the C signature every generated function has:
#: int f(const double *chi, double steer, const double *w, const double *eta, double *val, double *J)
_DOUBLE = ir.DoubleType()
_FNTY = ir.FunctionType(ir.IntType(32), [_DOUBLE.as_pointer(), _DOUBLE, _DOUBLE.as_pointer(), _DOUBLE.as_pointer(),
                                         _DOUBLE.as_pointer(), _DOUBLE.as_pointer()])


def _c_float_array(ty) -> bool:
    return isinstance(ty, types.Array) and ty.dtype == types.float64 and ty.layout == 'C'


@intrinsic
def call_linearise(typingctx, address, chi, steer, w, eta, val, J):
    """``f(chi, steer, w, eta, val, J)`` for the generated function at ``address`` (int64);
    the arrays (``w``: the wheel-speed inputs) must be C-contiguous float64. Returns the
    function's int32 (1: ok, 0: a guard left the recorded branch)."""
    if not (isinstance(address, types.Integer) and all(map(_c_float_array, (chi, w, eta, val, J)))
            and steer == types.float64):
        return None
    sig = types.int32(address, chi, steer, w, eta, val, J)

    def codegen(context, builder, signature, args):
        a, c, s, ww, e, v, j = args
        ty = signature.args

        def data(i, value):
            return context.make_array(ty[i])(context, builder, value).data

        fn = builder.inttoptr(a, _FNTY.as_pointer())
        return builder.call(fn, [data(1, c), s, data(3, ww), data(4, e), data(5, v), data(6, j)])

    return sig, codegen
