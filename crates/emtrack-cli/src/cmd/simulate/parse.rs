//! The pose and sphere arguments of `simulate`.

use emtrack_core::{EulerAngles, Pose, Sphere, SphericalPosition, nalgebra::Vector3};

use crate::cli_args::{warn_if_implausible_distance, warn_if_radians};

pub(super) fn parse_sphere(text: &str) -> Result<Sphere, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected X,Y,Z,RADIUS_M[,K]"))?;
    if !(v.len() == 4 || v.len() == 5) || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "{text:?}: expected four or five finite numbers X,Y,Z,RADIUS_M[,K]"
        ));
    }
    if v[3] <= 0.0 {
        return Err(format!("{text:?}: the radius must be positive"));
    }
    let response = v.get(4).copied().unwrap_or(1.0);
    if !(-0.5..=1.0).contains(&response) {
        return Err(format!("{text:?}: K = (μr−1)/(μr+2) lies in [−0.5, 1]"));
    }
    Ok(Sphere {
        centre_m: Vector3::new(v[0], v[1], v[2]),
        radius_m: v[3],
        response,
    })
}

pub(super) fn parse_pose(text: &str) -> Result<Pose, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI"))?;
    if v.len() != 6 {
        return Err(format!(
            "{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI, found {}",
            v.len()
        ));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(format!("{text:?}: every value must be finite"));
    }
    if v[0] <= 0.0 {
        return Err(format!("{text:?}: R must be positive"));
    }
    warn_if_implausible_distance("--pose R", v[0]);
    warn_if_radians("--pose", text, &v[1..]);
    Ok(Pose::from_spherical_euler(
        SphericalPosition::from_degrees(v[0], v[1], v[2]),
        EulerAngles::from_degrees(v[3], v[4], v[5]),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_argument() {
        let p = parse_pose("0.3,30,45,10,30,45").unwrap();
        assert!((p.position_m.norm() - 0.3).abs() < 1e-15);
        assert!(parse_pose("0.3,30,45").is_err());
        assert!(parse_pose("-0.3,30,45,10,30,45").is_err());
        assert!(parse_pose("0.3,30,45,10,30,nan").is_err());
        assert!(parse_pose("0.3,-30,45,-10,-30,-45").is_ok());
        assert!(parse_sphere("0.3,0.05,-0.02,0.01").is_ok());
        assert_eq!(parse_sphere("0,0,0,0.01,-0.5").unwrap().response, -0.5);
        assert!(parse_sphere("0,0,0,0").is_err());
        assert!(parse_sphere("0,0,0,0.01,2").is_err());
        assert!(parse_sphere("0,0,0").is_err());
    }
}
