"""The one field layer of the suite's YAML files: poses, values, and objects' own refusals."""

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader

TURN = Rotation.from_euler("xyz", [10.0, -20.0, 30.0], degrees=True)


def _reader(data: dict) -> FieldReader:
    return FieldReader("file.yaml", data, "top")


@pytest.mark.parametrize(
    "pose",
    [
        {"position_mm": [1, 2, 3], "rotation_deg": [10, -20, 30]},
        {"position_mm": [1, 2, 3], "quaternion_xyzw": TURN.as_quat().tolist()},
        {
            "matrix": np.vstack(
                [np.column_stack((TURN.as_matrix(), [1, 2, 3])), [0, 0, 0, 1]]
            ).tolist()
        },
    ],
    ids=["euler", "quaternion", "matrix"],
)
def test_the_three_forms_of_a_pose_give_one_transform(pose):
    T = _reader({"pose": pose}).pose("pose")
    np.testing.assert_allclose(T[:3, :3], TURN.as_matrix(), atol=1e-12)
    np.testing.assert_array_equal(T[:3, 3], [1, 2, 3])


def test_a_pose_without_rotation_is_upright_only_where_the_file_says_so():
    reader = _reader({"pose": {"position_mm": [1, 2, 3]}})
    np.testing.assert_array_equal(
        reader.pose("pose", default_rotation_deg=(0, 0, 0))[:3, :3], np.eye(3)
    )
    with pytest.raises(FieldError) as caught:
        reader.pose("pose")
    assert caught.value.field == "top.pose.quaternion_xyzw"
    assert "missing" in str(caught.value)


def test_a_pose_may_not_give_two_rotations():
    pose = {"position_mm": [1, 2, 3], "rotation_deg": [0, 0, 0], "quaternion_xyzw": [0, 0, 0, 1]}
    with pytest.raises(FieldError, match="not both"):
        _reader({"pose": pose}).pose("pose")


@dataclass(frozen=True)
class _Thing:
    size: float
    colour: str

    def __post_init__(self) -> None:
        if self.size <= 0:
            raise FieldError("size", "a positive size", self.size)
        if self.colour == "plaid":
            raise ValueError("plaid is not a colour")


def test_an_objects_refusal_names_its_field_in_the_file():
    reader = _reader({"thing": {"size": -1, "colour": "red"}})
    thing = reader.child("thing", ("size", "colour"))
    with pytest.raises(FieldError) as caught:
        thing.build(None, _Thing, size=thing.number("size"), colour=thing.text("colour"))
    assert (
        str(caught.value) == "file.yaml: field 'top.thing.size': expected a positive size, got -1.0"
    )
    assert caught.value.path == "file.yaml"


def test_a_refusal_without_a_field_names_the_mapping():
    reader = _reader({"thing": {"size": 1, "colour": "plaid"}})
    with pytest.raises(FieldError) as caught:
        reader.build("thing", _Thing, size=1.0, colour="plaid")
    assert caught.value.field == "top.thing"
    assert "plaid is not a colour" in str(caught.value)


def test_unknown_keys_are_listed_in_the_order_given():
    with pytest.raises(FieldError, match=r"one of: size, colour\), got unknown key 'weight'"):
        _reader({"thing": {"weight": 3}}).child("thing", ("size", "colour"))
