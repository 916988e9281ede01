//! The one grammar of a duration on the command line (`--budget`, `certs
//! --valid-for`): a number and a unit, several of them added (`8h`, `90m`,
//! `3600s`, `1.5h`, `1d12h`, `1h30m`), or a bare number of seconds.

use std::time::Duration;

/// Parses a duration into seconds (positive and finite).
pub fn parse_seconds(text: &str) -> Result<f64, String> {
    let t = text.trim();
    if t.is_empty() {
        return Err("empty duration".into());
    }
    if let Ok(s) = t.parse::<f64>() {
        return if s.is_finite() && s > 0.0 {
            Ok(s)
        } else {
            Err(format!("duration must be positive, got `{text}`"))
        };
    }
    let mut total = 0.0;
    let mut number = String::new();
    for c in t.chars() {
        if c.is_ascii_digit() || c == '.' {
            number.push(c);
            continue;
        }
        let unit = match c {
            'd' => 86400.0,
            'h' => 3600.0,
            'm' => 60.0,
            's' => 1.0,
            _ => {
                return Err(format!(
                    "`{text}`: unknown unit `{c}` (use d, h, m or s, e.g. 8h, 90m or 1d12h)"
                ))
            }
        };
        let n: f64 = number
            .parse()
            .map_err(|_| format!("`{text}`: expected a number before `{c}`"))?;
        total += n * unit;
        number.clear();
    }
    if !number.is_empty() {
        return Err(format!(
            "`{text}`: a unit must follow `{number}` (e.g. 8h, 90m, 3600s)"
        ));
    }
    if total > 0.0 && total.is_finite() {
        Ok(total)
    } else {
        Err(format!("duration must be positive, got `{text}`"))
    }
}

/// [`parse_seconds`] as a [`Duration`], for clap's `value_parser`.
pub fn parse_duration(text: &str) -> Result<Duration, String> {
    parse_seconds(text).map(Duration::from_secs_f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_in_several_units_and_their_sums() {
        assert_eq!(parse_seconds("8h"), Ok(28800.0));
        assert_eq!(parse_seconds("90m"), Ok(5400.0));
        assert_eq!(parse_seconds("3600s"), Ok(3600.0));
        assert_eq!(parse_seconds("1h30m"), Ok(5400.0));
        assert_eq!(parse_seconds("1d12h"), Ok(129_600.0));
        assert_eq!(parse_seconds("1.5h"), Ok(5400.0));
        assert_eq!(parse_seconds("3600"), Ok(3600.0));
        assert_eq!(parse_duration("12h"), Ok(Duration::from_secs(43_200)));
        assert_eq!(parse_duration("7d"), Ok(Duration::from_secs(604_800)));
        for bad in ["8x", "-3h", "h", "0m", "", "12h5"] {
            assert!(parse_seconds(bad).is_err(), "{bad}");
        }
    }
}
