"""Studies: each one module behind one small interface (:class:`.base.Study`): the horizon
study (:mod:`.horizons`), the team study (:mod:`.fleet`), sensitivity (:mod:`.sensitivity`),
DE against CasADi (:mod:`.compare`), the benchmarks (:mod:`.bench`) and the check against
BoTorch (:mod:`.botorch_check`). Importing this package imports nothing.
"""
