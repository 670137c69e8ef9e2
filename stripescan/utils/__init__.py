"""The shared base of every layer, as scikit-learn's ``sklearn.utils`` is of its estimators:
value checks and the one field error, YAML files read field by field, YAML text written, and
files written whole or not at all. It imports nothing else of ours, so drivers, calibration,
triangulation, modeling and the application may all use it."""
