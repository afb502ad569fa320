"""The text of a fit's report (pbrfit.report): its columns, and what its "± n/a" means. The
results are built as data (a FitResult needs no solver), so no fit runs here."""

from pbrfit import FitResult, Material


def _result(stderr, **fields):
    material = Material.specular_workflow((0.04, 0.04, 0.04), (0.5, 0.3, 0.2), 0.4)
    return FitResult(material, "schlick-ggx", stderr, rms=0.01, converged=True, message="converged", iterations=12,
                     seconds=0.5, n_pixels=1000, n_clipped=0, **fields)


ERRORS = {"f0": [0.001] * 3, "diffuse": [0.002] * 3, "albedo": [0.002] * 3, "roughness": 0.003, "alpha": 0.002,
          "exposure": 0.01, "white_balance": [0.004, 0.0, 0.005]}


def test_every_value_of_the_summary_starts_in_one_column():
    """``--scale white-balance --model specular`` printed "white bal.0.7224": the label was as
    wide as its column. Every value now starts in the same column, after a space."""
    text = _result(ERRORS, exposure=1.5, white_balance=(0.72, 1.0, 1.1)).summary()
    rows = [line for line in text.splitlines() if line.startswith("  ") and "±" in line]
    assert {line.split()[0] for line in rows} >= {"diffuse", "roughness", "f0", "exposure", "white"}
    starts = {line.index("±") - len("0.0000 ") for line in rows}
    assert len(starts) == 1, text
    assert "  white bal.  0.7200 ± 0.0040  1.0000 ± 0.0000  1.1000 ± 0.0050" in text.splitlines()


def test_a_missing_standard_error_is_explained_where_it_is_shown():
    """A standard error is None where the images do not constrain a value, where the
    parameters are not identifiable together, or where it is held on a bound
    (pbrfit.fitting.uncertainty.standard_errors); the report printed "± n/a" and never said so."""
    text = _result({**ERRORS, "diffuse": [0.002, 0.002, None], "albedo": [0.002, 0.002, None]}).summary()
    assert "0.2000 ± n/a" in text
    assert ("  ± n/a: no standard error: the images do not constrain that value (no pixel responds to it, or the "
            "parameters are not identifiable together), or it is held on a bound of its range, where the cost's "
            "curvature says nothing of how far it may move") in text.splitlines()
    assert "n/a" not in _result(ERRORS).summary()
