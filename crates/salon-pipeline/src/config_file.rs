//! Loading a `SalonConfig` from TOML. Every section is optional and falls back
//! to its documented default; an unknown key is an error that names the key and
//! its line.

use anyhow::{Context, Result};
use salon_core::SalonConfig;
use std::path::Path;

pub fn parse(text: &str, origin: &str) -> Result<SalonConfig> {
    let config: SalonConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    config.validate().with_context(|| format!("{origin}: invalid configuration"))?;
    Ok(config)
}

pub fn load(path: Option<&Path>) -> Result<SalonConfig> {
    match path {
        None => Ok(SalonConfig::default()),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("cannot read configuration {}", p.display()))?;
            parse(&text, &p.display().to_string())
        }
    }
}

/// The default configuration as TOML.
pub fn default_toml() -> Result<String> {
    Ok(toml::to_string(&SalonConfig::default())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_round_trips_through_toml() {
        let text = default_toml().unwrap();
        assert_eq!(parse(&text, "defaults").unwrap(), SalonConfig::default());
    }

    #[test]
    fn docs_configuration_shows_the_current_defaults() {
        // docs/configuration.md embeds `salon config`; keep it from going stale.
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/configuration.md")).unwrap();
        let start = doc.find("```toml\n").expect("a toml block") + 8;
        let end = start + doc[start..].find("```").unwrap();
        assert_eq!(
            parse(&doc[start..end], "docs/configuration.md").unwrap(),
            SalonConfig::default(),
            "regenerate with `salon config`"
        );
    }

    #[test]
    fn unknown_keys_are_refused_with_their_name_and_line() {
        let err = parse("[roughness]\nwindow_s = 1.0\nwidnow = 2\n", "test.toml").unwrap_err().to_string();
        assert!(err.contains("widnow") && err.contains("line 3"), "{err}");
        let err = parse("[rougness]\n", "test.toml").unwrap_err().to_string();
        assert!(err.contains("rougness"), "{err}");
    }

    #[test]
    fn sections_default_and_values_apply() {
        let c = parse("[buffer]\ncapacity = 12\n", "t").unwrap();
        assert_eq!(c.buffer.capacity, 12);
        assert_eq!(c.map, SalonConfig::default().map);
        let err = parse("[map]\nresolution_m = -1.0\n", "t").unwrap_err();
        assert!(format!("{err:#}").contains("map.resolution_m"), "{err:#}");
    }

    #[test]
    fn the_bundled_profiles_parse() {
        // Robot profiles (`salon replay`) sit in profiles/; engine configurations in its subfolders.
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles"));
        let (mut robots, mut engines) = (0, 0);
        for entry in walk(dir) {
            let text = std::fs::read_to_string(&entry).unwrap();
            let origin = entry.display().to_string();
            if entry.parent() == Some(dir) {
                crate::profile::Profile::parse(&text, &origin).unwrap();
                robots += 1;
            } else {
                parse(&text, &origin).unwrap();
                engines += 1;
            }
        }
        assert!(robots >= 4 && engines >= 1);
    }

    fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
        let mut out = vec![];
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else if p.extension().is_some_and(|x| x == "toml") {
                out.push(p);
            }
        }
        out
    }
}
