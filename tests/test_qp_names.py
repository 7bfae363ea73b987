"""Backend modules are named as their ``qp=`` names, and each says which QP form it reads."""

import importlib

import pytest

import superr
from superr.qp import QPBackend, available_backends, formulation, make_backend

#: the persistent paths and superr's own: qp= name -> the module that defines its class
OWN_MODULES = {"piqp": "piqp", "proxsuite": "proxsuite", "osqp": "osqp", "daqp": "daqp",
               "clarabel": "clarabel", "riccati": "riccati", "auto": "auto"}


@pytest.mark.parametrize("name", available_backends())
def test_every_backend_comes_from_the_module_of_its_name(name):
    """``qp="daqp"`` is ``superr.qp.daqp``; any other installed solver is the qpsolvers
    path, ``superr.qp.qpsolvers``; each one's formulation is stated."""
    be = make_backend(name)
    assert isinstance(be, QPBackend)
    module = f"superr.qp.{OWN_MODULES.get(name, 'qpsolvers')}"
    assert type(be).__module__ == module
    importlib.import_module(module)
    assert formulation(name).split(",")[0] in ("stage-wise", "sparse (CSC)", "condensed",
                                               "dense")


def test_formulations_say_what_each_backend_reads():
    """DAQP is the condensed dense QP, riccati the stage-wise one, PIQP the sparse CSC; the
    generic path says it goes through qpsolvers; an unknown name lists the known ones."""
    names = available_backends()
    if "daqp" in names:
        assert formulation("daqp").startswith("condensed, dense")
    if "riccati" in names:
        assert formulation("riccati").startswith("stage-wise")
    if "piqp" in names:
        assert formulation("piqp").startswith("sparse (CSC)")
        assert formulation("qpsolvers:piqp") == "sparse (CSC), through qpsolvers"
        assert type(make_backend("qpsolvers:piqp")).__module__ == "superr.qp.qpsolvers"
    with pytest.raises(superr.UnknownNameError, match="auto"):
        formulation("no-such-solver")


def test_superr_backends_shows_the_formulation():
    """Each line of ``superr backends`` carries its backend's formulation after the name."""
    from superr.bench import survey

    s = survey.Survey("daqp", formulation("daqp") if "daqp" in available_backends()
                      else "condensed, dense")
    row = survey.format_row(s)
    assert row.split()[0] == "daqp" and "[condensed, dense" in row
    assert "[QP it reads]" in survey.header(5, 1)
