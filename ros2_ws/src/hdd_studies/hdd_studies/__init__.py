"""The paper studies: Section 5, Section 6 and the analysis of recorded bags (see
``docs/reproduction.md`` and ``docs/spinstand.md``).
"""
