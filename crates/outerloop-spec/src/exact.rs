//! Fixed-length arrays read from a file with their length checked.
//!
//! serde's `[T; N]` takes the first `N` values of a longer sequence and drops the rest without
//! a word (`kp = [0.3, 0.3, 0.3, 99]` read as three gains). These read the whole sequence and
//! refuse any other length, naming what was expected and what was found; the file's parser
//! adds the field and the line. Use with `#[serde(deserialize_with = "…")]`.

use serde::{Deserialize, Deserializer, de::Error as _};

/// An array of exactly `N` values.
pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let v = Vec::<T>::deserialize(d)?;
    let found = v.len();
    v.try_into()
        .map_err(|_| D::Error::custom(format!("expected {N} values, found {found}")))
}

/// An optional array of exactly `N` values (with `#[serde(default)]` for a missing field).
pub fn option_array<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    match Option::<Vec<T>>::deserialize(d)? {
        None => Ok(None),
        Some(v) => {
            let found = v.len();
            v.try_into()
                .map(Some)
                .map_err(|_| D::Error::custom(format!("expected {N} values, found {found}")))
        }
    }
}

/// Rows of exactly `N` values each (the row named in the message).
pub fn rows<'de, D, T, const N: usize>(d: D) -> Result<Vec<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Vec::<Vec<T>>::deserialize(d)?
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let found = r.len();
            r.try_into().map_err(|_| {
                D::Error::custom(format!("row {i}: expected {N} values, found {found}"))
            })
        })
        .collect()
}

/// A table of rows of exactly `N` values each (`k[i][j]`, both indices named in the message).
pub fn tables<'de, D, T, const N: usize>(d: D) -> Result<Vec<Vec<[T; N]>>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Vec::<Vec<Vec<T>>>::deserialize(d)?
        .into_iter()
        .enumerate()
        .map(|(i, t)| {
            t.into_iter()
                .enumerate()
                .map(|(j, r)| {
                    let found = r.len();
                    r.try_into().map_err(|_| {
                        D::Error::custom(format!("[{i}][{j}]: expected {N} values, found {found}"))
                    })
                })
                .collect()
        })
        .collect()
}

/// `x > limit`, or `x` NaN: a comparison that a NaN cannot pass (a NaN cycle in a file passed
/// `(a − b).abs() > ε` checks as "equal").
pub fn nan_or_above(x: f64, limit: f64) -> bool {
    x.is_nan() || x > limit
}

#[cfg(test)]
mod tests {
    use crate::inner::InnerLoopParams;
    use crate::laws::ExtrapolationFile;

    /// A parameter file and a predictor file with one value too many in one row are refused
    /// naming the field and the row; the right lengths are read.
    #[test]
    fn artifact_rows_of_the_wrong_length_are_refused() {
        let params = |row: &str| {
            format!(
                "cycle_ms = 12.0\nn_d = 1\nk_q = [{row}]\n[observer]\ndead_time_cycles = 2\ntime_constant_ms = 30.0\nrms_error_rad = 0.0\n[fit]\nsamples = 10\nresidual_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\ntarget_rms_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nscan = []\n"
            )
        };
        let six = "[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]";
        let seven = "[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 5.0]";
        assert!(toml::from_str::<InnerLoopParams>(&params(six)).is_ok());
        let e = toml::from_str::<InnerLoopParams>(&params(seven))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("k_q") && e.contains("row 0: expected 6 values, found 7"),
            "{e}"
        );
        let predictor = |row: &str| {
            format!(
                "cycle_ms = 12.0\nlatency_cycles = 2\nn_p = 1\nk = [[{row}]]\nobservations = 5\n"
            )
        };
        assert!(toml::from_str::<ExtrapolationFile>(&predictor("[1.0, 0.0, 0.0]")).is_ok());
        let e = toml::from_str::<ExtrapolationFile>(&predictor("[1.0, 0.0]"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("[0][0]: expected 3 values, found 2"), "{e}");
    }
}
