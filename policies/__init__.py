"""CamVLA-lite policies (image + language + proprio, behaviour cloning) and the SB3 bridge.

The policies arrive with the behaviour-cloning issue; the environments they act in are in
:mod:`camvla_suite` and :mod:`wrappers`.
"""
