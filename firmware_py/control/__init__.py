"""The control step: estimator, FWNN/FBFN adaptive sliding laws, LQR baseline, mixer.

Pure: numbers in, numbers out; no I/O, no clock, no logging; preallocated. See docs/control.md.
"""
