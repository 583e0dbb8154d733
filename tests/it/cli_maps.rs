//! `anistitch maps …`: example maps written and decoded back.

use crate::support::*;

#[test]
fn example_maps_are_written_as_pngs() {
    let dir = scratch();
    for name in [
        "flat",
        "gradient",
        "circles",
        "horizontal",
        "circles-tangent",
    ] {
        let out = format!("{name}.png");
        cli_ok(
            dir.path(),
            &["maps", "example", name, "--size", "40", "--out", &out],
        );
        let img = image::open(dir.path().join(&out)).expect("a PNG");
        assert_eq!((img.width(), img.height()), (40, 40));
    }
    let list = cli_ok(dir.path(), &["maps", "list"]);
    assert!(list.contains("circles-normal"));
}

#[test]
fn bad_example_arguments_exit_2() {
    let dir = scratch();
    cli_err(
        dir.path(),
        &["maps", "example", "nope", "--out", "x.png"],
        "NAME",
    );
    cli_err(
        dir.path(),
        &["maps", "example", "flat", "--size", "0", "--out", "x.png"],
        "--size",
    );
    cli_err(
        dir.path(),
        &["maps", "example", "flat", "--out", "/nonexistent/dir/x.png"],
        "--out",
    );
    let e = cli_err(
        dir.path(),
        &["maps", "example", "flat", "--out", "x.jpg"],
        "--out",
    );
    assert!(e.contains(".png"), "{e}");
    assert!(!dir.path().join("x.jpg").exists());
}
