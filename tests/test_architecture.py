"""ARCHITECTURE.md's effect state table is the one the runtimes produce."""
import os

from ase_lsm.state_table import BEGIN, END, state_table


def test_architecture_state_table_matches_the_runtimes():
    path = os.path.join(os.path.dirname(__file__), "..", "ARCHITECTURE.md")
    text = open(path).read()
    assert BEGIN in text and END in text
    embedded = text[text.index(BEGIN):text.index(END) + len(END)]
    assert embedded == state_table(), ("ARCHITECTURE.md is stale: paste the output of "
                                       "python -m ase_lsm.state_table")
