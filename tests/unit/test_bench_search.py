"""The headroom oracle's summary, rebuilt from what a (partial) run printed."""

import pytest


@pytest.fixture(scope="module")
def bench(benchmark_script):
    return benchmark_script("bench_search")


LOG = """cloudy seed 0: mdenas search 64 s, derived the base
  base: test EPE 0.700 (604,729 parameters, 187 s)
  derived: test EPE 0.700 (604,729 parameters, 180 s)
  random 0: test EPE 0.900 (430,041 parameters, 160 s)
cloudy seed 1: mdenas search 60 s, derived the base
  base: test EPE 0.800 (604,729 parameters, 187 s)
  derived: test EPE 0.800 (604,729 parameters, 180 s)
  random 0: test EPE 1.000 (430,041 parameters, 160 s)
rainy seed 0: mdenas search 60 s, derived the base
  base: test EPE 1.500 (604,729 parameters, 187 s)
"""


def test_a_partial_log_gives_the_table_and_the_paired_summary(bench, tmp_path, capsys):
    (tmp_path / "oracle.log").write_text(LOG)
    table = bench.table_from_log(tmp_path / "oracle.log")
    assert table == {"cloudy": {"base": {0: 0.7, 1: 0.8}, "derived": {0: 0.7, 1: 0.8}, "random 0": {0: 0.9, 1: 1.0}},
                     "rainy": {"base": {0: 1.5}}}
    bench.print_summary(table)
    out = capsys.readouterr().out
    assert "range 0.200 px" in out and "seed spread (mean std over seeds) 0.071 px" in out
    assert "derived - base: +0.000 px" in out and "rainy: not enough finished genotypes" in out
