//! AFL++ target: URDF loading into poco's robot model (parse, validate, kinematic chains).
fn main() {
    let file = poco_afl::scratch_file("urdf");
    afl::fuzz!(|bytes: &[u8]| {
        poco_afl::put(&file, bytes);
        if let Err(e) = poco_robot::Robot::from_urdf_file(&file) {
            poco_afl::refused(&e.to_string(), &file);
        }
    });
}
