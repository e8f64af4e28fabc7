//! The result columns are declared once (`grove::with_result_columns!`): every column reaches
//! `Results`, `TreeResult` (the same values) and the Python stub's `PlanResult`, with its type.

use grove::search::{RESULT_COLUMNS, Results};

#[test]
fn every_result_column_is_in_tree_and_in_the_python_stub() {
    // `tree(t)` serializes every column, with its row's width.
    let mut r = Results::new(3, 4);
    r.visits[4..8].copy_from_slice(&[1, 2, 3, 4]);
    r.network_value[1] = 0.25;
    let row = serde_json::to_value(r.tree(1)).unwrap();
    let fields = row.as_object().unwrap();
    assert_eq!(fields.len(), RESULT_COLUMNS.len());
    for c in RESULT_COLUMNS {
        let v = &fields[c.name];
        match c.shape {
            "[B, A]" => assert_eq!(v.as_array().map(Vec::len), Some(4), "{}", c.name),
            "[B]" => assert!(v.is_number(), "{}: {v}", c.name),
            other => panic!("{}: shape {other}", c.name),
        }
    }
    assert_eq!(row["visits"], serde_json::json!([1, 2, 3, 4]));
    assert_eq!(row["network_value"], serde_json::json!(0.25));
    // The stub of `grove.PlanResult` names every column with its NumPy type.
    let stub = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python/grove/_grove.pyi"),
    )
    .unwrap();
    let start = stub
        .find("class PlanResult:")
        .expect("the stub has PlanResult");
    let end = stub[start + 1..]
        .find("\nclass ")
        .map_or(stub.len(), |e| start + 1 + e);
    let class = &stub[start..end];
    for c in RESULT_COLUMNS {
        let ty = if c.dtype == "u32" { "I64" } else { "F32" };
        let want = format!("def {}(self) -> {ty}:", c.python);
        assert!(
            class.contains(&want),
            "python/grove/_grove.pyi: PlanResult lacks `{want}` (column `{}`, {} {}): add it",
            c.name,
            c.dtype,
            c.shape
        );
    }
}
