import math

import pytest

from benchtool.model.params import BOARD_NAMES, TABLE_3_1, ControllerParams, derive, table_5_1
from benchtool.protocols import board_contract


def test_board_names_exist_in_the_contract():
    etc = {p.name for p in board_contract.ETC_PARAMS}
    assert set(BOARD_NAMES.values()) <= etc
    assert "ETC_VARIANT" in etc


def test_board_round_trip_and_codes():
    b = TABLE_3_1.replace(variant="thesis").to_board_params()
    assert b["ETC_PHI_L"] == TABLE_3_1.phi_l and b["ETC_C_PHI"] == 0.817 and b["ETC_VPHI_MAX"] == 1.425
    assert b["ETC_DELTA_PHI"] == 0.1999 and b["ETC_DELTA_Z"] == 0.0961 and b["ETC_TAU_XY_MAX"] == 0.15
    assert b["ETC_J1"] == 0.0085 and b["ETC_VARIANT"] == board_contract.VariantCode.THESIS
    assert ControllerParams.from_board_params({**b, "ETC_RULE": 3}) == TABLE_3_1.replace(variant="thesis")


def test_contract_defaults_are_table_5_1_with_table_3_1_theta():
    defaults = {p.name: p.default for p in board_contract.ETC_PARAMS}
    p = ControllerParams.from_board_params(defaults)
    assert p == table_5_1(TABLE_3_1.J1, TABLE_3_1.J2)


def test_dict_round_trip():
    assert ControllerParams.from_dict(TABLE_3_1.to_dict()) == TABLE_3_1
    with pytest.raises(ValueError, match="bogus"):
        ControllerParams.from_dict({**TABLE_3_1.to_dict(), "bogus": 1})
    d = TABLE_3_1.to_dict()
    del d["c_phi"]
    with pytest.raises(ValueError, match="c_phi"):
        ControllerParams.from_dict(d)


@pytest.mark.parametrize(
    "field,value",
    [
        ("c_phi", -1.0),
        ("J1", 0.0),
        ("r_phi", 1.0),
        ("variant", "nope"),
        ("phi_u", 3.2),
        ("Dphi", 2.0),
        ("txy", float("nan")),
        ("dz", "x"),
    ],
)
def test_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TABLE_3_1.replace(**{field: value})


def test_table_5_1():
    p = table_5_1(0.02)
    assert p.r_phi == 0.5 and p.J1 == 0.02 and math.isclose(p.J2, 0.02 * 14 / 8.5)
    assert p.replace(r_phi=0.75, J1=TABLE_3_1.J1, J2=TABLE_3_1.J2) == TABLE_3_1


def test_derive_reproduces_table_3_1_phi_values():
    p = derive(0.15, 0.03, 8.5e-3, 14e-3)
    # Table 3.1 prints 3-4 significant digits (and c_phi = 0.8165 is printed 0.817): agree to 0.2 %
    for name, printed in (("c_phi", 0.817), ("dphi", 0.1999), ("vphimax", 1.425), ("c_th", 0.109)):
        assert math.isclose(getattr(p, name), printed, rel_tol=2e-3), name
    # the defining relations hold exactly
    assert math.isclose(-p.c_phi * p.phi_l + p.dphi * p.vphimax, 0.95 * 0.15)
    assert math.isclose(p.dphi, 1.2 * math.sqrt(4 * p.J1 * p.c_phi))
    with pytest.raises(ValueError, match="J1"):
        derive(0.15, 0.03, -1.0, 14e-3)
