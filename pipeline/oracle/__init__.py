"""The learned oracle of locally-guided RHP (thesis ch. 6).

features  the 85-input / 14-output layout in the stance-foot contact frame, and back (numpy only)
network   the numpy forward pass the planner calls (numpy + safetensors)
dataset   cycles.parquet rows -> dataset rows (pandas)
training  the torch regressor (fit / predict / save)
Import the submodules directly; this package imports nothing heavy.
"""
