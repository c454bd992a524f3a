"""The argument layout of the generated Theorem 2 law (control-law.md §2.4, §2.8): the order of
the ``gains`` and ``const`` arrays that ``elastic_law.pack_gains`` writes and the generated
``elastic_generated.elastic_law_eval`` reads. Its own module so that the generator
(``codegen.generate_elastic``) can use it without importing the module it generates.
"""

from __future__ import annotations

GAINS_LAYOUT = (
    'gamma',
    'beta1',
    'alpha2',
    'alpha3',
    'alpha4',
    'alpha5',
    'c3',
    'c4',
    'G1',
    'G2',
    'G3',
    'G4',
    'G5',
    'G6',
)
CONST_LAYOUT = ('delta_1', 'delta_2', 'alpha_sq')
# the scalar gains a controller sets by name (the G's come as one array, the delta's too)
SCALAR_GAINS = GAINS_LAYOUT[:8] + ('alpha_sq',)
