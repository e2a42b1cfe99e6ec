"""Counting the torch operators a piece of learner code issues (each one a kernel launch and
some microseconds of Python on a GPU), shared by the learner tests that bound them."""

from torch.profiler import ProfilerActivity, profile

VIEW_OPS = ("aten::select", "aten::slice", "aten::view")
"""Operators that only make a view: no kernel is launched."""


def top_level_ops(fn, views: bool = True) -> list[str]:
    """Names of the ``aten`` operators ``fn()`` calls directly (not those that other ``aten``
    operators call inside), in call order; ``views=False`` leaves out :data:`VIEW_OPS`."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return [e.name for e in prof.events() if e.name.startswith("aten::")
            and (e.cpu_parent is None or not e.cpu_parent.name.startswith("aten::"))
            and (views or e.name not in VIEW_OPS)]
