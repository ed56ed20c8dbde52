"""A Python method file that does not import (tests/python/test_harness.py)."""
import no_such_module_of_mabdi_bench  # noqa: F401


class Never:
    pass
