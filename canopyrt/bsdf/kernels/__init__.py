"""numba scalar kernels of every leaf scattering model, for use inside other ``@njit`` code.

Each model module offers ``*_eval_pdf(wi..., wo..., params...) -> (f, pdf)``,
``*_sample(wi..., u0, u1, u2, params...) -> (wo_x, wo_y, wo_z, f, pdf)`` and
``*_lobe_probs(...)``: the probabilities with which ``sample`` picks its lobes (in the order
it tests ``u0`` against them). Directions are unit vectors in the local frame, pointing away from
the surface, ``z`` the leaf normal (front side ``+z``). A failed sample (total internal
reflection, a facet that sends light back, a tangent direction) returns ``wo = -wi``, ``f = 0``,
``pdf = 0``: callers terminate the path when ``pdf == 0``.
"""
