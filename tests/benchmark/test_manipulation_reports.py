"""The closed loop's report scripts render what their results hold: per-object counts of the
real-object benchmark pooled over feasible episodes, and the camera comparison side by side."""

from repo_scripts import load_repo_script


def _record(instance, grasp, overall, failure=None):
    return {"instance": instance, "grasp_success": grasp, "overall_success": overall, "failure": failure}


def test_real_objects_pool_the_feasible_episodes_per_object():
    report = load_repo_script("benchmarks/real_objects.py")
    records = [_record("cup", True, True), _record("cup", True, False, "placed off target"), _record("cup", False, False, "infeasible (cup: no pose)"),
               _record("mug", True, True)]
    objects = report.per_object(records)
    assert objects == {"cup": {"episodes": 3, "feasible": 2, "grasped": 2, "placed": 1}, "mug": {"episodes": 1, "feasible": 1, "grasped": 1, "placed": 1}}
    assert report.pooled(objects) == {"feasible": 3, "grasp": 1.0, "overall": 2 / 3}
    results = {"command": "c", "code_version": "v", "episodes": 3, "seed": 0, "rows": [
        {"category": "mug", "row": "oracle", "objects": objects, "pooled": report.pooled(objects), "summary": {"failures": {"none": 2, "placed off target": 1, "infeasible": 1}}},
    ]}
    text = report.real_objects_table(results)
    assert "| mug | oracle | 3 | 1.00 | 0.67 | placed off target 1 |" in text and "| oracle | 1/2 (2) | 1/1 (1) |" in text


def test_the_camera_comparison_puts_its_rows_side_by_side():
    report = load_repo_script("benchmarks/in_hand_cameras.py")
    summary = {"overall_success": 0.5, "median_final_place_offset_m": 0.012, "median_final_place_offset_rad": 0.1}
    rows = [{"category": "guitar", "method": "useek", "row": name, "summary": summary} for name, *_ in report.ROWS]
    text = report.cameras_table({"command": "c", "code_version": "v", "episodes": 2, "seed": 0, "rows": rows})
    assert "| guitar | useek | 0.50 | 0.50 | 0.50 | 0.50 | 12.0 / 0.100 | 12.0 / 0.100 | 12.0 / 0.100 | 12.0 / 0.100 |" in text
