//! `poses.csv`: joint readings and the tracked tip, one configuration a row.
//!
//! Columns `alpha1_deg..alphan_deg,beta1_mm..betan_mm,x_mm,y_mm,z_mm`, and
//! optionally `qw,qx,qy,qz` (a 6-DOF coil's orientation; read and kept, not
//! used by the position fit). Header required, `#` comment lines allowed,
//! extra columns ignored. The rotations are taken after Level 1: relative
//! to the calibrated rotational homes (joint reading minus `alpha_c_deg`);
//! the translations are raw joint readings (their offsets are what Level 2
//! identifies).

use std::io::{Read, Write};

use ctcr_model::Joints;
use nalgebra::Vector3;

use crate::Level2Error;

/// One recorded configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Rotations (deg) relative to the calibrated homes, innermost first.
    pub alpha_deg: Vec<f64>,
    /// Translation joint readings (mm), innermost first.
    pub beta_mm: Vec<f64>,
    /// Measured tip position (mm, tracker frame = base frame unless a
    /// registration is identified).
    pub tip_mm: Vector3<f64>,
    /// Measured orientation quaternion (w, x, y, z), when the coil has 6 DOF.
    pub quat: Option<[f64; 4]>,
}

impl Pose {
    /// The joint readings as model joints (rad, m).
    pub fn joints(&self) -> Joints {
        Joints::from_deg_mm(&self.alpha_deg, &self.beta_mm)
    }
}

/// The header of an n-tube poses file (without the optional quaternion).
pub fn header(n: usize, with_quat: bool) -> Vec<String> {
    let mut h: Vec<String> = (1..=n).map(|i| format!("alpha{i}_deg")).collect();
    h.extend((1..=n).map(|i| format!("beta{i}_mm")));
    h.extend(["x_mm", "y_mm", "z_mm"].map(String::from));
    if with_quat {
        h.extend(["qw", "qx", "qy", "qz"].map(String::from));
    }
    h
}

/// Reads a poses file for an n-tube robot. Every value must be a finite
/// number; the error names the pose (data row) and column.
pub fn read_poses<R: Read>(reader: R, n: usize) -> Result<Vec<Pose>, Level2Error> {
    read_rows(reader, n, true)
}

/// Reads configurations (joint readings) for an n-tube robot: the joint
/// columns of a poses file, e.g. `ctcr plan --level2` output; tip columns,
/// if any, are ignored.
pub fn read_configs<R: Read>(reader: R, n: usize) -> Result<Vec<Joints>, Level2Error> {
    Ok(read_rows(reader, n, false)?
        .iter()
        .map(Pose::joints)
        .collect())
}

/// Poses with (or, `with_tip` false, without: tip 0) the tip columns.
fn read_rows<R: Read>(reader: R, n: usize, with_tip: bool) -> Result<Vec<Pose>, Level2Error> {
    let mut rdr = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(reader);
    let head: Vec<String> = rdr
        .headers()
        .map_err(Level2Error::PosesCsv)?
        .iter()
        .map(str::to_string)
        .collect();
    let mut want = header(n, false);
    if !with_tip {
        want.truncate(2 * n);
    }
    let mut cols = Vec::with_capacity(want.len());
    for w in &want {
        match head.iter().position(|h| h == w) {
            Some(c) => cols.push(c),
            None => {
                return Err(Level2Error::PosesFile(format!(
                    "no column '{w}': the robot has {n} tubes, so the header needs {}",
                    want.join(",")
                )))
            }
        }
    }
    let quat_cols: Option<Vec<usize>> = ["qw", "qx", "qy", "qz"]
        .iter()
        .map(|q| head.iter().position(|h| h == q))
        .collect::<Option<_>>()
        .filter(|_| with_tip);
    let mut poses = Vec::new();
    for (k, rec) in rdr.records().enumerate() {
        let pose = k + 1;
        let rec = rec.map_err(|source| Level2Error::PoseCsv { pose, source })?;
        let get = |c: usize, name: &str| -> Result<f64, Level2Error> {
            let text = rec.get(c).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| Level2Error::Pose {
                pose,
                message: format!("{name} = '{text}' is not a number"),
            })?;
            if !v.is_finite() {
                return Err(Level2Error::Pose {
                    pose,
                    message: format!("{name} = {text} is not a finite number"),
                });
            }
            Ok(v)
        };
        let vals: Vec<f64> = cols
            .iter()
            .zip(&want)
            .map(|(&c, w)| get(c, w))
            .collect::<Result<_, _>>()?;
        let quat = match &quat_cols {
            Some(qc) => {
                let q: Vec<f64> = qc
                    .iter()
                    .zip(["qw", "qx", "qy", "qz"])
                    .map(|(&c, w)| get(c, w))
                    .collect::<Result<_, _>>()?;
                Some([q[0], q[1], q[2], q[3]])
            }
            None => None,
        };
        poses.push(Pose {
            alpha_deg: vals[..n].to_vec(),
            beta_mm: vals[n..2 * n].to_vec(),
            tip_mm: if with_tip {
                Vector3::new(vals[2 * n], vals[2 * n + 1], vals[2 * n + 2])
            } else {
                Vector3::zeros()
            },
            quat,
        });
    }
    Ok(poses)
}

/// One pose as a `poses.csv` row (shortest round-trip decimals), with the
/// quaternion columns if asked and present.
pub fn pose_record(p: &Pose, with_quat: bool) -> Vec<String> {
    let mut row: Vec<String> = p
        .alpha_deg
        .iter()
        .chain(&p.beta_mm)
        .chain(p.tip_mm.iter())
        .map(|v| format!("{v:?}"))
        .collect();
    if with_quat {
        row.extend(p.quat.iter().flatten().map(|v| format!("{v:?}")));
    }
    row
}

/// Writes poses in the format [`read_poses`] reads (shortest round-trip
/// decimals); the quaternion columns only when every pose has one.
pub fn write_poses<W: Write>(writer: W, poses: &[Pose]) -> Result<(), Level2Error> {
    let io = Level2Error::PosesCsv;
    let n = poses.first().map_or(0, |p| p.alpha_deg.len());
    let with_quat = !poses.is_empty() && poses.iter().all(|p| p.quat.is_some());
    let mut w = csv::Writer::from_writer(writer);
    w.write_record(header(n, with_quat)).map_err(io)?;
    for p in poses {
        w.write_record(pose_record(p, with_quat)).map_err(io)?;
    }
    w.flush().map_err(Level2Error::PosesWrite)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors_name_the_pose() {
        let p = Pose {
            alpha_deg: vec![1.5, -2.0],
            beta_mm: vec![-100.0, -50.25],
            tip_mm: Vector3::new(0.1, -20.0, 150.0),
            quat: None,
        };
        let mut buf = Vec::new();
        write_poses(&mut buf, &[p.clone(), p.clone()]).unwrap();
        let back = read_poses(&buf[..], 2).unwrap();
        assert_eq!(back, vec![p.clone(), p]);
        let text = "# comment\nalpha1_deg,alpha2_deg,beta1_mm,beta2_mm,x_mm,y_mm,z_mm\n0,0,-1,-1,0,0,1\n0,NaN,-1,-1,0,0,1\n";
        let e = read_poses(text.as_bytes(), 2).unwrap_err().to_string();
        assert!(e.contains("pose 2") && e.contains("alpha2_deg"), "{e}");
        let e = read_poses(text.as_bytes(), 3).unwrap_err().to_string();
        assert!(e.contains("alpha3_deg"), "{e}");
        // Configurations need only the joint columns.
        let c = read_configs(
            "alpha1_deg,alpha2_deg,beta1_mm,beta2_mm\n90,0,-1,-2\n".as_bytes(),
            2,
        )
        .unwrap();
        assert_eq!(c.len(), 1);
        assert!((c[0].alpha_rad[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(c[0].beta_m, vec![-1e-3, -2e-3]);
    }
}
