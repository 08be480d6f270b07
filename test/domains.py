"""DDS domain ids of the tests, shiftable so two checkouts can test on one machine at once."""

import os


def domain_id(base: int) -> int:
    """A test's DDS domain: its base id plus PP_TEST_DOMAIN_OFFSET (0 by default).

    Two checkouts testing on one machine at once set different offsets, so their node
    processes never discover each other (every domain stays within 0..232).
    """
    offset = int(os.environ.get("PP_TEST_DOMAIN_OFFSET", "0"))
    domain = base + offset
    if not 0 <= domain <= 232:
        raise ValueError(f"PP_TEST_DOMAIN_OFFSET={offset}: domain {domain} outside 0..232")
    return domain
