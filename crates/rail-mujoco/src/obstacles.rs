//! Obstacles as rail's oriented boxes (the `rail verify` scene schema: `center`,
//! `half_extents`, `rotation` `[w, x, y, z]`), and the scene file built from them.

use serde::Serialize;

/// One obstacle box, named after its geom in the simulator.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObstacleBox {
    pub name: String,
    pub center: [f64; 3],
    pub half_extents: [f64; 3],
    /// Unit quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
}

#[derive(Serialize)]
struct BoxSpec<'a> {
    center: &'a [f64; 3],
    half_extents: &'a [f64; 3],
    rotation: &'a [f64; 4],
}

#[derive(Serialize)]
struct BaseSpec<'a> {
    position: &'a [f64; 3],
    rotation: [f64; 4],
}

#[derive(Serialize)]
struct SceneSpec<'a> {
    robot: &'static str,
    base: BaseSpec<'a>,
    obstacles: Vec<BoxSpec<'a>>,
}

/// A `rail verify` scene: the built-in Panda at `base` (no rotation) among `boxes`, in their
/// order (the verifier's `obstacle` index is the position in `boxes`).
pub fn scene_json(base: &[f64; 3], boxes: &[ObstacleBox]) -> String {
    let spec = SceneSpec {
        robot: "panda",
        base: BaseSpec {
            position: base,
            rotation: [1.0, 0.0, 0.0, 0.0],
        },
        obstacles: boxes
            .iter()
            .map(|b| BoxSpec {
                center: &b.center,
                half_extents: &b.half_extents,
                rotation: &b.rotation,
            })
            .collect(),
    };
    serde_json::to_string_pretty(&spec).expect("plain numbers always serialise")
}

/// The row-major rotation matrix of the quaternion `[w, x, y, z]` (normalised first).
pub fn quat_to_mat(q: [f64; 4]) -> [f64; 9] {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// The quaternion `[w, x, y, z]` of a row-major rotation matrix (Shepperd's method), with
/// `w >= 0`.
pub fn mat_to_quat(m: &[f64; 9]) -> [f64; 4] {
    let (m00, m01, m02, m10, m11, m12, m20, m21, m22) = (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]);
    let tr = m00 + m11 + m22;
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|x| sign * x / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_a_yaw() {
        let a: f64 = 0.7;
        let (s, c) = a.sin_cos();
        let q = mat_to_quat(&[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]);
        let (hs, hc) = (0.5 * a).sin_cos();
        for (x, y) in q.iter().zip([hc, 0.0, 0.0, hs]) {
            assert!((x - y).abs() < 1e-15);
        }
        // A half turn about x (trace -1 branch).
        let q = mat_to_quat(&[1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]);
        assert!((q[1].abs() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn scene_has_exactly_the_verify_schema() {
        let b = ObstacleBox {
            name: "clutter:0".into(),
            center: [1.0, 2.0, 3.0],
            half_extents: [0.1, 0.2, 0.3],
            rotation: [1.0, 0.0, 0.0, 0.0],
        };
        let v: serde_json::Value = serde_json::from_str(&scene_json(&[0.0, 0.0, 0.5], &[b])).unwrap();
        assert_eq!(v["robot"], "panda");
        assert_eq!(v["base"]["position"][2], 0.5);
        let o = v["obstacles"][0].as_object().unwrap();
        let mut keys: Vec<&str> = o.keys().map(|k| k.as_str()).collect();
        keys.sort();
        assert_eq!(keys, ["center", "half_extents", "rotation"]);
    }
}
