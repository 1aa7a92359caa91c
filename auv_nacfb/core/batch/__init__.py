"""The batched engine of issue 12: N runs of one scenario structure stepped together.

Component-major arrays: a batch state is a (10, N) C-contiguous float64 array (row i is state
component i of every run), a per-run scalar an (N,) array or, when it is the same for every
run, a plain float (:func:`~auv_nacfb.core.batch.common.uniform`). Every function is a
transcription of the scalar code (the same expressions in the same order), elementwise over
the run axis: no run depends on another, nor on its position in the batch. The only
differences from the scalar engine are numpy's SIMD transcendental functions (sin, cos,
atan2, ...) against libm's ``math.*``, about 1 ulp per call.

Modules: ``common`` (:class:`~auv_nacfb.core.batch.common.BatchUnsupported`, ``uniform``),
``plant`` (eqs 3, 4, 48 and their RK4 step), ``disturbance`` (eq 47), ``guidance`` (eqs 5-11,
the virtual target law, the paths of core/paths.py, the crab compensation).
"""
