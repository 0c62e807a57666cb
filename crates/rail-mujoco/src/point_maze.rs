//! D4RL's maze2d point maze as MuJoCo runs it: the peer that rail-env's walls
//! (`rail_env::walls`) are validated against. The model has D4RL's figures (`maze_model.py`:
//! timestep 0.01 s, Euler, 20 solver iterations, no gravity; joint damping 1; geoms
//! frictionless (`condim="1"`) with margin 0.002 and density 1000; a sphere of radius 0.1 on two
//! slide joints; wall cells as boxes of half-size 0.5; motors of gear 100 with controls in
//! [-1, 1]) in rail's coordinates: cell `(i, j)` centred at `(i, j)` (D4RL shifts the particle
//! body by 1.2 and the walls by 1, which only moves the origin).

/// The MJCF text of the point maze whose wall cells are `walls`.
pub fn point_maze_xml(walls: &[(i64, i64)]) -> String {
    let mut xml = String::from(
        r#"<mujoco model="point_maze">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
  <default>
    <joint damping="1" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/>
  </default>
  <worldbody>
    <geom name="ground" size="40 40 0.25" pos="0 0 -0.1" type="plane" contype="1" conaffinity="0"/>
    <body name="particle" pos="0 0 0">
      <geom name="particle_geom" type="sphere" size="0.1" contype="1"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
"#,
    );
    for (i, j) in walls {
        xml.push_str(&format!(
            "    <geom name=\"wall_{i}_{j}\" type=\"box\" pos=\"{i} {j} 0\" size=\"0.5 0.5 0.2\" conaffinity=\"1\"/>\n"
        ));
    }
    xml.push_str(
        r#"  </worldbody>
  <actuator>
    <motor joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
    <motor joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
  </actuator>
</mujoco>
"#,
    );
    xml
}

#[cfg(feature = "mujoco")]
pub use sim::PointMazeSim;

#[cfg(feature = "mujoco")]
mod sim {
    use crate::MujocoError;
    use mujoco_rs::prelude::{MjData, MjModel};
    use std::sync::Arc;

    /// The point maze in MuJoCo, stepped as D4RL's `MazeEnv.step` does: the control clipped to
    /// [-1, 1], the velocity to [-5, 5] per axis, then one `mj_step`.
    pub struct PointMazeSim {
        data: MjData<Arc<MjModel>>,
    }

    impl PointMazeSim {
        /// The maze whose wall cells are `walls`, the ball at rest at the origin.
        pub fn new(walls: &[(i64, i64)]) -> Result<PointMazeSim, MujocoError> {
            let model = Arc::new(
                MjModel::from_xml_string(&super::point_maze_xml(walls))
                    .map_err(|e| MujocoError::Simulator(format!("compiling the point maze: {e:?}")))?,
            );
            let data = MjData::try_new(model).map_err(|e| MujocoError::Simulator(format!("{e:?}")))?;
            Ok(PointMazeSim { data })
        }

        /// `[x, y, vx, vy]`.
        pub fn state(&self) -> [f64; 4] {
            let (q, v) = (self.data.qpos(), self.data.qvel());
            [q[0], q[1], v[0], v[1]]
        }

        /// Puts the ball at `s` (`[x, y, vx, vy]`).
        pub fn set_state(&mut self, s: [f64; 4]) {
            self.data.qpos_mut()[..2].copy_from_slice(&s[..2]);
            self.data.qvel_mut()[..2].copy_from_slice(&s[2..]);
            self.data.forward();
        }

        /// One control step; returns the state after it.
        pub fn step(&mut self, u: [f64; 2]) -> [f64; 4] {
            for v in &mut self.data.qvel_mut()[..2] {
                *v = v.clamp(-5.0, 5.0);
            }
            let ctrl = self.data.ctrl_mut();
            ctrl[0] = u[0].clamp(-1.0, 1.0);
            ctrl[1] = u[1].clamp(-1.0, 1.0);
            self.data.step();
            self.state()
        }
    }
}
