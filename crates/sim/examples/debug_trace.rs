use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let task = args[1].clone();
    let seed: u64 = args[2].parse()?;
    let config = EnvConfig { rgb_front: None, rgb_wrist: None, ..EnvConfig::default() };
    let mut env = SimEnv::new(&task, config)?;
    let mut obs = env.reset(seed)?;
    let plan = env.layout().unwrap().plan.clone();
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    for _ in 0..250 {
        let a = expert.act(&obs);
        let (o, info) = env.step(&a)?;
        obs = o;
        let layout = env.layout().unwrap();
        let scene = env.scene().unwrap();
        let obj = scene.world.bodies.get(layout.target).map(|b| *b.position()).unwrap();
        let rel = layout.plan.goal.inverse() * obj;
        let tcp = env.gripper().unwrap().tcp_pose(scene);
        println!("{:3} {:8} obj-goal [{:6.1} {:6.1} {:6.1}] mm tilt {:5.1} att {} f [{:5.1} {:5.1} {:5.1}] tcp z {:.3} inhand {:?}", info.step, expert.phase_name(),
            rel.translation.x*1e3, rel.translation.y*1e3, rel.translation.z*1e3, poco_sim::math::rotation_angle(rel.rotation).to_degrees(),
            env.gripper().unwrap().attachment().is_some(), info.external_force[0], info.external_force[1], info.external_force[2], tcp.translation.z,
            obs.privileged.in_hand_pose.iter().map(|v| (v*1000.0).round()/1000.0).collect::<Vec<_>>());
        if info.step == 85 || info.step == 100 {
            let body = scene.world.bodies.get(layout.target).unwrap();
            for &c in body.colliders() {
                for p in scene.contacts_of(c) {
                    let other = scene.world.colliders.get(p.other).unwrap();
                    let sh = other.shape().as_cuboid().map(|c| c.half_extents);
                    println!("   contact collider {:?} other role {:?} half {:?} at {:?} force {:?}", c, poco_sim::world::role_of(other.user_data), sh, p.point, p.force);
                }
            }
        }
        if info.done { break; }
    }
    Ok(())
}
