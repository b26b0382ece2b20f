"""benchmarks/README.md is what the committed JSON records give (`python -m jaxrl_cc.bench.results`)."""

from jaxrl_cc.bench import results


def test_results_tables_are_generated_from_the_records():
    assert results.main(["--check"]) == 0, "run: python -m jaxrl_cc.bench.results"
    text = results.render()
    assert "| SAC | H100 | default | 5M | ≥ 4,500 | 4,586 [4,216, 4,994] at 474 s, 3.02M |" in text
    assert text.count("](physics_precision_h200.json)") == 2
