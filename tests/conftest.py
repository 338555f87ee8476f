import os

from hypothesis import settings

settings.register_profile("default", deadline=None, max_examples=200)
# benchmarks/mutation_benchmarks.py runs the tests once per mutant: fewer examples there
settings.register_profile("mutation", deadline=None, max_examples=25)
settings.load_profile(os.environ.get("WMR_HIL_HYPOTHESIS_PROFILE", "default"))
