"""The step: the coupled vehicle-track equations (coupling.py), Newmark-beta (newmark.py), wheel-rail contact
(contact.py), the structured step compiled by Numba (compiled.py, compiling.py) and its tangent and adjoint
(tangent.py)."""
