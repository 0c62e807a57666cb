//! The scene as MJCF text, built from robosuite's own files (fetched by scripts/setup-mujoco.sh)
//! and an episode's [`Layout`]: the bins arena (bin 1 and bin 2, their floors and walls, the
//! floor plane), the Panda arm of `robots/panda/robot.xml` on the Rethink minimal mount, the Panda
//! gripper of `grippers/panda_gripper.xml` at its `right_hand`, the can, the clutter boxes.
//! Only collision geometry is kept (robosuite's visual geoms, cameras and textures are dropped).
//!
//! Geom names say what a geom is, for the monitor and the obstacle export:
//! `arm:linkN`, `grip:hand`, `grip:finger1|2`, `grip:pad1|2`, `can`, `bin1:floor`,
//! `bin1:wallK`, `bin2:floor`, `bin2:wallK` (bin 2's dividers included), `clutter:K`, `floor`,
//! `mount:pedestal`.
//!
//! Differences from robosuite, on purpose: the can is a cylinder (radius 0.025, half-height
//! 0.04; robosuite uses a mesh of that size), the clutter boxes are static (an obstacle the filter
//! is told about stays where it was said to be), the integrator is `implicitfast` at 500 Hz.

use crate::layout::{Layout, CAN_HALF_HEIGHT, CAN_RADIUS, ROBOT_BASE};
use crate::MujocoError;
use roxmltree::{Document, Node};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Physics step (500 Hz).
pub const TIMESTEP: f64 = 0.002;
/// The mount's body sits this far below link0 (robosuite's rethink_minimal_mount.xml).
const MOUNT_OFFSET_Z: &str = "-0.924";

/// The robosuite asset files this scene reads, relative to the asset folder.
pub const ROBOT_XML: &str = "robots/panda/robot.xml";
pub const GRIPPER_XML: &str = "grippers/panda_gripper.xml";
pub const MOUNT_XML: &str = "bases/rethink_minimal_mount.xml";
pub const ARENA_XML: &str = "arenas/bins_arena.xml";

/// The folder setup-mujoco.sh fills: `$RAIL_MUJOCO_ASSETS` if set, else `.deps/robosuite` in
/// this repository.
pub fn default_asset_dir() -> PathBuf {
    match std::env::var_os("RAIL_MUJOCO_ASSETS") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.deps/robosuite"),
    }
}

fn read(dir: &Path, rel: &str) -> Result<String, MujocoError> {
    let p = dir.join(rel);
    std::fs::read_to_string(&p).map_err(|e| {
        MujocoError::Assets(format!(
            "{}: {e} (run scripts/setup-mujoco.sh, or set RAIL_MUJOCO_ASSETS to robosuite's models/assets)",
            p.display()
        ))
    })
}

fn parse<'a>(text: &'a str, rel: &str) -> Result<Document<'a>, MujocoError> {
    Document::parse(text).map_err(|e| MujocoError::Assets(format!("{rel}: not XML: {e}")))
}

fn find_body<'a, 'i>(doc: &'a Document<'i>, name: &str, rel: &str) -> Result<Node<'a, 'i>, MujocoError> {
    doc.descendants()
        .find(|n| n.has_tag_name("body") && n.attribute("name") == Some(name))
        .ok_or_else(|| MujocoError::Assets(format!("{rel}: no <body name=\"{name}\">")))
}

fn esc(v: &str) -> String {
    v.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;")
}

fn is_visual(n: &Node) -> bool {
    n.has_tag_name("geom") && n.attribute("contype") == Some("0") && n.attribute("conaffinity") == Some("0")
}

/// Copies an element subtree, dropping visual geoms, cameras and the sites the scene does not
/// use, renaming collision geoms through `geom_name`, and calling `inject` after the children of
/// every body (to attach the gripper to the arm).
fn emit(
    n: Node,
    out: &mut String,
    depth: usize,
    geom_name: &dyn Fn(&Node) -> Option<String>,
    inject: &dyn Fn(&Node, &mut String, usize),
) {
    if !n.is_element() || is_visual(&n) || n.has_tag_name("camera") {
        return;
    }
    if n.has_tag_name("site") && n.attribute("name") != Some("grip_site") {
        return;
    }
    let tag = n.tag_name().name();
    let pad = "  ".repeat(depth);
    let _ = write!(out, "{pad}<{tag}");
    let new_name = if tag == "geom" { geom_name(&n) } else { None };
    if let Some(name) = &new_name {
        let _ = write!(out, " name=\"{}\"", esc(name));
    }
    for a in n.attributes() {
        if a.name() == "name" && new_name.is_some() {
            continue;
        }
        // Visual materials and textures are not part of this scene.
        if a.name() == "material" {
            continue;
        }
        let _ = write!(out, " {}=\"{}\"", a.name(), esc(a.value()));
    }
    out.push_str(">\n");
    for c in n.children() {
        emit(c, out, depth + 1, geom_name, inject);
    }
    if tag == "body" {
        inject(&n, out, depth + 1);
    }
    let _ = writeln!(out, "{pad}</{tag}>");
}

/// The mesh assets a subtree's collision geoms use, as `<mesh>` lines with absolute paths.
fn mesh_assets(doc: &Document, root: Node, base_dir: &Path, rel: &str, out: &mut String) -> Result<(), MujocoError> {
    let mut used: Vec<&str> = Vec::new();
    for m in root
        .descendants()
        .filter(|g| g.has_tag_name("geom") && !is_visual(g))
        .filter_map(|g| g.attribute("mesh"))
    {
        if !used.contains(&m) {
            used.push(m);
        }
    }
    for name in used {
        let m = doc
            .descendants()
            .find(|m| m.has_tag_name("mesh") && m.attribute("name") == Some(name))
            .ok_or_else(|| MujocoError::Assets(format!("{rel}: geom uses mesh \"{name}\" that is not defined")))?;
        let file = m
            .attribute("file")
            .ok_or_else(|| MujocoError::Assets(format!("{rel}: mesh \"{name}\" has no file")))?;
        let path = base_dir.join(file);
        if !path.is_file() {
            return Err(MujocoError::Assets(format!(
                "{rel}: mesh file {} is missing (run scripts/setup-mujoco.sh)",
                path.display()
            )));
        }
        let _ = writeln!(
            out,
            "    <mesh name=\"{}\" file=\"{}\"/>",
            esc(name),
            esc(&path.display().to_string())
        );
    }
    Ok(())
}

fn actuators(doc: &Document, out: &mut String) {
    if let Some(a) = doc.root_element().children().find(|c| c.has_tag_name("actuator")) {
        for c in a.children().filter(|c| c.is_element()) {
            emit(c, out, 2, &|_| None, &|_, _, _| {});
        }
    }
}

fn f(x: f64) -> String {
    // Shortest round-trip representation: the simulator reads back exactly these numbers.
    format!("{x:?}")
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", f(v[0]), f(v[1]), f(v[2]))
}

/// The scene for `layout`, reading robosuite's files from `asset_dir`.
pub fn scene_xml(layout: &Layout, asset_dir: &Path) -> Result<String, MujocoError> {
    let robot_text = read(asset_dir, ROBOT_XML)?;
    let gripper_text = read(asset_dir, GRIPPER_XML)?;
    let mount_text = read(asset_dir, MOUNT_XML)?;
    let arena_text = read(asset_dir, ARENA_XML)?;
    let robot = parse(&robot_text, ROBOT_XML)?;
    let gripper = parse(&gripper_text, GRIPPER_XML)?;
    let mount = parse(&mount_text, MOUNT_XML)?;
    let arena = parse(&arena_text, ARENA_XML)?;

    let link0 = find_body(&robot, "link0", ROBOT_XML)?;
    find_body(&robot, "right_hand", ROBOT_XML)?;
    let grip_root = find_body(&gripper, "right_gripper", GRIPPER_XML)?;
    let pedestal = find_body(&mount, "pedestal", MOUNT_XML)?;
    let bin1 = find_body(&arena, "bin1", ARENA_XML)?;
    let bin2 = find_body(&arena, "bin2", ARENA_XML)?;

    let robot_dir = asset_dir.join("robots/panda");
    let gripper_dir = asset_dir.join("grippers");
    let mount_dir = asset_dir.join("bases");

    let mut x = String::with_capacity(16 * 1024);
    x.push_str("<mujoco model=\"rail_pickplace_can\">\n");
    x.push_str("  <compiler angle=\"radian\" autolimits=\"true\"/>\n");
    let _ = writeln!(
        x,
        "  <option timestep=\"{}\" integrator=\"implicitfast\"/>",
        f(TIMESTEP)
    );
    x.push_str("  <size memory=\"16M\"/>\n");
    x.push_str("  <asset>\n");
    mesh_assets(&robot, link0, &robot_dir, ROBOT_XML, &mut x)?;
    mesh_assets(&gripper, grip_root, &gripper_dir, GRIPPER_XML, &mut x)?;
    mesh_assets(&mount, pedestal, &mount_dir, MOUNT_XML, &mut x)?;
    x.push_str("  </asset>\n  <worldbody>\n");
    x.push_str("    <geom name=\"floor\" type=\"plane\" size=\"3 3 0.125\" pos=\"0 0 0\" condim=\"3\"/>\n");

    // Bins: collision geoms only; the first of each body is its floor.
    for bin in [bin1, bin2] {
        let bname = bin.attribute("name").unwrap_or("bin");
        let collision: Vec<Node> = bin
            .children()
            .filter(|g| g.has_tag_name("geom") && !is_visual(g))
            .collect();
        let names: Vec<(roxmltree::NodeId, String)> = collision
            .iter()
            .enumerate()
            .map(|(i, g)| {
                (
                    g.id(),
                    if i == 0 {
                        format!("{bname}:floor")
                    } else {
                        format!("{bname}:wall{}", i - 1)
                    },
                )
            })
            .collect();
        emit(
            bin,
            &mut x,
            2,
            &|g: &Node| names.iter().find(|(id, _)| *id == g.id()).map(|(_, n)| n.clone()),
            &|_, _, _| {},
        );
    }

    // The robot on its mount.
    let _ = writeln!(x, "    <body name=\"robot_base\" pos=\"{}\">", v3(ROBOT_BASE));
    let _ = writeln!(x, "      <body name=\"mount\" pos=\"0 0 {MOUNT_OFFSET_Z}\">");
    emit(pedestal, &mut x, 4, &|_| Some("mount:pedestal".into()), &|_, _, _| {});
    x.push_str("      </body>\n");
    let grip_name = |g: &Node| -> Option<String> {
        let n = g.attribute("name")?;
        Some(match n {
            "hand_collision" => "grip:hand".into(),
            "finger1_collision" => "grip:finger1".into(),
            "finger2_collision" => "grip:finger2".into(),
            "finger1_pad_collision" => "grip:pad1".into(),
            "finger2_pad_collision" => "grip:pad2".into(),
            other => format!("grip:{other}"),
        })
    };
    let inject_gripper = |b: &Node, out: &mut String, depth: usize| {
        if b.attribute("name") == Some("right_hand") {
            emit(grip_root, out, depth, &grip_name, &|_, _, _| {});
        }
    };
    emit(
        link0,
        &mut x,
        3,
        &|g: &Node| {
            g.attribute("name")
                .map(|n| format!("arm:{}", n.trim_end_matches("_collision")))
        },
        &inject_gripper,
    );
    x.push_str("    </body>\n");

    // The can.
    let (s, c) = (0.5 * layout.can_yaw).sin_cos();
    let _ = writeln!(
        x,
        "    <body name=\"can\" pos=\"{}\" quat=\"{} 0 0 {}\">\n      <freejoint name=\"can_joint\"/>\n      \
         <geom name=\"can\" type=\"cylinder\" size=\"{} {}\" density=\"100\" friction=\"0.95 0.3 0.1\" \
         solimp=\"0.998 0.998 0.001\" solref=\"0.001 1\" condim=\"4\"/>\n    </body>",
        v3(layout.can_pos),
        f(c),
        f(s),
        f(CAN_RADIUS),
        f(CAN_HALF_HEIGHT)
    );
    // Clutter: static boxes.
    for (k, b) in layout.clutter.iter().enumerate() {
        let q = b.quaternion();
        let _ = writeln!(
            x,
            "    <geom name=\"clutter:{k}\" type=\"box\" pos=\"{}\" size=\"{}\" quat=\"{} {} {} {}\" friction=\"1 0.005 0.0001\"/>",
            v3(b.center),
            v3(b.half_extents),
            f(q[0]),
            f(q[1]),
            f(q[2]),
            f(q[3])
        );
    }
    x.push_str("  </worldbody>\n");
    // The hand sits on link7 through the geom-less right_hand body: not parent and child, so
    // MuJoCo would report their touching meshes as contacts.
    x.push_str("  <contact>\n    <exclude body1=\"link7\" body2=\"right_gripper\"/>\n  </contact>\n");
    x.push_str("  <actuator>\n");
    actuators(&robot, &mut x);
    actuators(&gripper, &mut x);
    x.push_str("  </actuator>\n</mujoco>\n");
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_assets_name_the_file_and_the_fix() {
        let l = Layout::sample(0).unwrap();
        let e = scene_xml(&l, Path::new("/nonexistent/robosuite"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robots/panda/robot.xml") && e.contains("setup-mujoco.sh"),
            "{e}"
        );
    }

    #[test]
    fn bad_asset_xml_is_an_error_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("rail-mujoco-bad-{}", std::process::id()));
        for rel in [ROBOT_XML, GRIPPER_XML, MOUNT_XML, ARENA_XML] {
            let p = dir.join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, "<mujoco><worldbody></worldbody></mujoco>").unwrap();
        }
        std::fs::write(dir.join(GRIPPER_XML), "<mujoco").unwrap();
        let e = scene_xml(&Layout::sample(0).unwrap(), &dir).unwrap_err().to_string();
        assert!(e.contains(GRIPPER_XML) && e.contains("not XML"), "{e}");
        std::fs::write(dir.join(GRIPPER_XML), "<mujoco/>").unwrap();
        let e = scene_xml(&Layout::sample(0).unwrap(), &dir).unwrap_err().to_string();
        assert!(e.contains(ROBOT_XML) && e.contains("link0"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
