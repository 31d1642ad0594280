"""Section 5 of the paper: the in-process loop, its study and its command line
(see ``docs/reproduction.md``).
"""
