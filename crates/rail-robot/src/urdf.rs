//! URDF chains: revolute, continuous and fixed joints; collision geometry box, cylinder and
//! sphere, each enclosed by a box in its link frame. The joint variables are the movable
//! joints in file order.

use crate::error::RobotError;
use crate::model::{Joint, JointLimits, Link, LinkBox, Pose, RobotModel};
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;
use std::path::Path;

fn parse_vec(s: Option<&str>, default: [f64; 3], what: &str) -> Result<Vector3<f64>, String> {
    let Some(s) = s else {
        return Ok(Vector3::from(default));
    };
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{what}: \"{s}\" is not three numbers"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("{what}: \"{s}\" is not three finite numbers"));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// URDF's `rpy`: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rpy_matrix(rpy: &Vector3<f64>) -> Matrix3<f64> {
    let (sr, cr) = rpy.x.sin_cos();
    let (sp, cp) = rpy.y.sin_cos();
    let (sy, cy) = rpy.z.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

fn origin_of(node: Option<roxmltree::Node>, what: &str) -> Result<Pose, String> {
    let Some(o) = node else {
        return Ok(Pose::identity());
    };
    let xyz = parse_vec(o.attribute("xyz"), [0.0; 3], &format!("{what} origin xyz"))?;
    let rpy = parse_vec(o.attribute("rpy"), [0.0; 3], &format!("{what} origin rpy"))?;
    Ok(Pose {
        rotation: rpy_matrix(&rpy),
        translation: xyz,
    })
}

fn num(n: roxmltree::Node, attr: &str, what: &str) -> Result<f64, String> {
    let s = n
        .attribute(attr)
        .ok_or_else(|| format!("{what}: missing attribute {attr}"))?;
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{what}: {attr}=\"{s}\" is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{what}: {attr} must be finite"));
    }
    Ok(v)
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(tag))
}

/// The box of one `<collision>` element in its link's frame.
fn collision_box(c: roxmltree::Node, link: &str) -> Result<LinkBox, String> {
    let what = format!("link {link} collision");
    let pose = origin_of(child(c, "origin"), &what)?;
    let geom = child(c, "geometry").ok_or_else(|| format!("{what}: missing <geometry>"))?;
    let shape = geom
        .children()
        .find(|n| n.is_element())
        .ok_or_else(|| format!("{what}: empty <geometry>"))?;
    let half = match shape.tag_name().name() {
        "box" => parse_vec(shape.attribute("size"), [f64::NAN; 3], &format!("{what} box size"))? * 0.5,
        "cylinder" => {
            let r = num(shape, "radius", &what)?;
            let l = num(shape, "length", &what)?;
            Vector3::new(r, r, 0.5 * l)
        }
        "sphere" => Vector3::repeat(num(shape, "radius", &what)?),
        other => {
            return Err(format!(
                "{what}: geometry <{other}> is not supported (use box, cylinder or sphere)"
            ))
        }
    };
    if half.iter().any(|h| !h.is_finite() || *h < 0.0) {
        return Err(format!("{what}: sizes must be finite and >= 0"));
    }
    LinkBox::from_rotation_matrix(pose.translation, half, pose.rotation).map_err(|e| format!("{what}: {e}"))
}

/// Deepest element nesting a URDF may have (real ones nest 4-5 deep); the XML parser
/// recurses per level, so a hostile file would overflow the stack.
pub const MAX_NESTING: usize = 256;

/// An upper bound of the element nesting depth of `text`, stopping early past `limit`.
/// Counts start tags (not `</`, `<!`, `<?`) and subtracts end tags and `/>`; markup inside
/// comments can only make it larger, never hide depth.
fn nesting_exceeds(text: &str, limit: usize) -> bool {
    let b = text.as_bytes();
    let (mut depth, mut i) = (0usize, 0usize);
    while i < b.len() {
        if b[i] == b'<' {
            match b.get(i + 1) {
                Some(b'/') => depth = depth.saturating_sub(1),
                Some(b'!') | Some(b'?') | None => {}
                Some(_) => {
                    let end = b[i..].iter().position(|&c| c == b'>').map_or(b.len(), |k| i + k);
                    if end > i && b[end - 1] != b'/' {
                        depth += 1;
                        if depth > limit {
                            return true;
                        }
                    }
                    i = end;
                }
            }
        }
        i += 1;
    }
    false
}

/// Parse URDF text; `path` only labels errors.
pub fn parse_urdf(text: &str, path: &Path) -> Result<RobotModel, RobotError> {
    let err = |msg: String| RobotError::Urdf {
        path: path.to_path_buf(),
        msg,
    };
    if nesting_exceeds(text, MAX_NESTING) {
        return Err(err(format!("elements nest deeper than {MAX_NESTING} levels")));
    }
    let doc = roxmltree::Document::parse(text).map_err(|e| err(format!("not valid XML: {e}")))?;
    let robot = doc.root_element();
    if !robot.has_tag_name("robot") {
        return Err(err("root element must be <robot>".into()));
    }
    let mut volumes: HashMap<String, Vec<LinkBox>> = HashMap::new();
    let mut link_order = Vec::new();
    for l in robot.children().filter(|n| n.has_tag_name("link")) {
        let name = l
            .attribute("name")
            .ok_or_else(|| err("a <link> has no name".into()))?
            .to_string();
        let boxes = l
            .children()
            .filter(|n| n.has_tag_name("collision"))
            .map(|c| collision_box(c, &name))
            .collect::<Result<Vec<_>, _>>()
            .map_err(err)?;
        if volumes.insert(name.clone(), boxes).is_some() {
            return Err(err(format!("link {name} defined twice")));
        }
        link_order.push(name);
    }
    struct J {
        parent: String,
        origin: Pose,
        joint: Joint,
    }
    let mut by_child: HashMap<String, J> = HashMap::new();
    let mut n_joints = 0;
    let mut limits = Vec::new();
    for j in robot.children().filter(|n| n.has_tag_name("joint")) {
        let name = j.attribute("name").ok_or_else(|| err("a <joint> has no name".into()))?;
        let what = format!("joint {name}");
        let ty = j
            .attribute("type")
            .ok_or_else(|| err(format!("{what}: missing type")))?;
        let parent = child(j, "parent")
            .and_then(|p| p.attribute("link"))
            .ok_or_else(|| err(format!("{what}: missing <parent link>")))?;
        let childl = child(j, "child")
            .and_then(|p| p.attribute("link"))
            .ok_or_else(|| err(format!("{what}: missing <child link>")))?;
        for l in [parent, childl] {
            if !volumes.contains_key(l) {
                return Err(err(format!("{what}: unknown link {l}")));
            }
        }
        if child(j, "mimic").is_some() {
            // A mimic follower is not an independent joint: verifying it as one would certify
            // configurations the robot cannot take. Refused until mimic is modelled.
            return Err(err(format!(
                "{what}: <mimic> joints are not supported (the follower would be verified as an independent joint); make it fixed or remove the mimic"
            )));
        }
        let origin = origin_of(child(j, "origin"), &what).map_err(err)?;
        let (joint, lim) = match ty {
            "fixed" => (Joint::Fixed, None),
            "revolute" | "continuous" => {
                let axis = parse_vec(
                    child(j, "axis").and_then(|a| a.attribute("xyz")),
                    [1.0, 0.0, 0.0],
                    &format!("{what} axis"),
                )
                .map_err(err)?;
                if axis.norm() < 1e-9 {
                    return Err(err(format!("{what}: axis must be non-zero")));
                }
                let l = child(j, "limit");
                let vel = match l.and_then(|l| l.attribute("velocity")) {
                    Some(_) => num(l.unwrap(), "velocity", &what).map_err(err)?,
                    None => {
                        return Err(err(format!(
                            "{what}: <limit velocity=...> is required (the verifier checks speed limits)"
                        )))
                    }
                };
                let (lo, hi) = if ty == "revolute" {
                    let l = l.unwrap();
                    (
                        num(l, "lower", &what).map_err(err)?,
                        num(l, "upper", &what).map_err(err)?,
                    )
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                };
                if lo > hi || vel <= 0.0 {
                    return Err(err(format!("{what}: need lower <= upper and velocity > 0")));
                }
                let index = n_joints;
                n_joints += 1;
                (
                    Joint::Revolute {
                        axis: axis.normalize(),
                        index,
                    },
                    Some((lo, hi, vel)),
                )
            }
            other => {
                return Err(err(format!(
                    "{what}: joint type {other} is not supported (revolute, continuous, fixed)"
                )))
            }
        };
        if let Some(l) = lim {
            limits.push(l);
        }
        if by_child
            .insert(
                childl.to_string(),
                J {
                    parent: parent.to_string(),
                    origin,
                    joint,
                },
            )
            .is_some()
        {
            return Err(err(format!("link {childl} has two parent joints")));
        }
    }
    let roots: Vec<&String> = link_order.iter().filter(|l| !by_child.contains_key(*l)).collect();
    if roots.len() != 1 {
        return Err(err(format!("expected exactly one root link, found {}", roots.len())));
    }
    // Topological order: breadth first from the root.
    let mut links: Vec<Link> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut queue = std::collections::VecDeque::from([roots[0].clone()]);
    while let Some(name) = queue.pop_front() {
        let (parent, origin, joint) = match by_child.get(&name) {
            Some(j) => (Some(index[&j.parent]), j.origin, j.joint),
            None => (None, Pose::identity(), Joint::Fixed),
        };
        index.insert(name.clone(), links.len());
        links.push(Link {
            name: name.clone(),
            parent,
            origin,
            joint,
            volumes: volumes[&name].clone(),
        });
        for l in &link_order {
            if by_child.get(l).is_some_and(|j| j.parent == name) {
                queue.push_back(l.clone());
            }
        }
    }
    if links.len() != link_order.len() {
        return Err(err("the links do not form one tree (a cycle or a detached link)".into()));
    }
    let model = RobotModel {
        name: robot.attribute("name").unwrap_or("urdf").to_string(),
        links,
        n_joints,
        limits: JointLimits {
            q_min: limits.iter().map(|l| l.0).collect(),
            q_max: limits.iter().map(|l| l.1).collect(),
            qd_max: limits.iter().map(|l| l.2).collect(),
            qdd_max: None,
        },
    };
    model.validate().map_err(|e| err(e.to_string()))?;
    Ok(model)
}

/// Read and parse a URDF file.
pub fn load_urdf(path: &Path) -> Result<RobotModel, RobotError> {
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::link_poses;

    const TWO_LINK: &str = r#"<robot name="two">
      <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
      <link name="upper"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
      <link name="tool"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2"/></joint>
      <joint name="j2" type="fixed"><parent link="upper"/><child link="tool"/><origin xyz="0 0 0.5" rpy="0 0 1.5707963267948966"/></joint>
    </robot>"#;

    #[test]
    fn parses_a_chain() {
        let m = parse_urdf(TWO_LINK, Path::new("two.urdf")).unwrap();
        assert_eq!(m.n_joints, 1);
        assert_eq!(m.links.len(), 3);
        assert_eq!(m.links[1].volumes[0].half_extents(), &Vector3::new(0.05, 0.05, 0.25));
        // Rotating j1 by pi/2 about y sends the tool from z = 0.6 to x = 0.5.
        let p = link_poses(&m, &Pose::identity(), &[std::f64::consts::FRAC_PI_2]);
        assert!(
            (p[2].translation - Vector3::new(0.5, 0.0, 0.1)).norm() < 1e-12,
            "{}",
            p[2].translation
        );
        assert_eq!(m.limits.qd_max, vec![2.0]);
        assert!(m.limits.qdd_max.is_none());
    }

    #[test]
    fn rejects_bad_urdf_with_a_reason() {
        let cases = [
            ("<robot><link name='a'/>", "not valid XML"),
            (
                r#"<robot><link name="a"/><link name="b"/><joint name="j" type="prismatic"><parent link="a"/><child link="b"/></joint></robot>"#,
                "prismatic",
            ),
            (
                r#"<robot><link name="a"><collision><geometry><mesh filename="x.stl"/></geometry></collision></link></robot>"#,
                "mesh",
            ),
            (r#"<robot><link name="a"/><link name="b"/></robot>"#, "root"),
            (
                r#"<robot><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="0" upper="1"/></joint></robot>"#,
                "velocity",
            ),
            (
                r#"<robot><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="zz"/></joint></robot>"#,
                "unknown link zz",
            ),
            (
                r#"<robot><link name="a"/><link name="b"/><joint name="grip2" type="revolute"><parent link="a"/><child link="b"/><limit lower="0" upper="1" velocity="1"/><mimic joint="grip1" multiplier="-1"/></joint></robot>"#,
                "joint grip2: <mimic> joints are not supported",
            ),
        ];
        for (text, needle) in cases {
            let e = parse_urdf(text, Path::new("bad.urdf")).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }
}
