//! The query string of central's reads, parsed once: every parameter known, bounded and
//! checked, an unknown or repeated one refused with a 400 naming it.

use super::error::{ApiError, ApiResult};
use std::collections::{BTreeMap, BTreeSet};

const KNOWN: [&str; 12] = [
    "site",
    "parameter_set",
    "exclude",
    "group_by",
    "by_site",
    "instrument",
    "instrument_version",
    "item",
    "a",
    "b",
    "alternative",
    "alpha",
];

const MAX_QUERY_BYTES: usize = 4096;
const MAX_VALUE_BYTES: usize = 1024;

/// The parameters as given, by name.
#[derive(Debug, Default)]
pub struct Params(BTreeMap<&'static str, String>);

impl Params {
    pub fn parse(raw: Option<&str>) -> ApiResult<Params> {
        let raw = raw.unwrap_or("");
        if raw.len() > MAX_QUERY_BYTES {
            return Err(ApiError::bad_request(format!(
                "the query string is over {MAX_QUERY_BYTES} bytes"
            )));
        }
        let mut out = BTreeMap::new();
        for (k, v) in form_urlencoded::parse(raw.as_bytes()) {
            let Some(name) = KNOWN.into_iter().find(|n| *n == k) else {
                return Err(ApiError::bad_param(
                    &k,
                    format!("unknown parameter (expected one of: {})", KNOWN.join(", ")),
                ));
            };
            if v.len() > MAX_VALUE_BYTES {
                return Err(ApiError::bad_param(name, "the value is too long"));
            }
            if out.insert(name, v.into_owned()).is_some() {
                return Err(ApiError::bad_param(name, "give this parameter once"));
            }
        }
        Ok(Params(out))
    }

    pub fn get(&self, name: &str) -> Option<&str> {
        self.0
            .get(name)
            .map(String::as_str)
            .filter(|v| !v.is_empty())
    }

    /// A comma-separated list (empty items dropped).
    pub fn list(&self, name: &str) -> Vec<String> {
        self.get(name)
            .map(|v| {
                v.split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(str::to_owned)
                    .collect()
            })
            .unwrap_or_default()
    }

    pub fn flag(&self, name: &str) -> ApiResult<bool> {
        match self.get(name) {
            None | Some("false") => Ok(false),
            Some("true") => Ok(true),
            Some(v) => Err(ApiError::bad_param(
                name,
                format!("`{v}` is not true or false"),
            )),
        }
    }

    /// The pooled-read filters of study `study`, whose sites are `study_sites`.
    pub fn pool(&self, study: uuid::Uuid, study_sites: &[String]) -> ApiResult<crate::reads::Pool> {
        let sites = self.list("site");
        for s in &sites {
            if !study_sites.contains(s) {
                return Err(ApiError::bad_param(
                    "site",
                    format!(
                        "`{s}` is not a site of this study ({})",
                        study_sites.join(", ")
                    ),
                ));
            }
        }
        let mut exclude = BTreeSet::new();
        for p in self.list("exclude") {
            if !is_pseudonym(&p) {
                return Err(ApiError::bad_param(
                    "exclude",
                    format!("`{p}` is not a study pseudonym (S- and 24 hex digits)"),
                ));
            }
            exclude.insert(p);
        }
        let parameter_set = self.get("parameter_set").map(str::to_owned);
        if parameter_set.as_ref().is_some_and(|s| s.len() > 128) {
            return Err(ApiError::bad_param(
                "parameter_set",
                "a set label is at most 128 bytes",
            ));
        }
        Ok(crate::reads::Pool {
            study,
            sites: (!sites.is_empty()).then_some(sites),
            parameter_set,
            exclude,
        })
    }
}

/// `S-` and 24 lower-case hex digits: the site export's pseudonym.
pub fn is_pseudonym(p: &str) -> bool {
    p.len() == 26
        && p.starts_with("S-")
        && p[2..]
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_repeated_and_oversized_parameters_are_refused_by_name() {
        let e = Params::parse(Some("sites=a")).unwrap_err();
        assert_eq!(e.field(), Some("sites"));
        let e = Params::parse(Some("site=a&site=b")).unwrap_err();
        assert_eq!(e.field(), Some("site"));
        let long = format!("item={}", "x".repeat(MAX_VALUE_BYTES + 1));
        assert_eq!(
            Params::parse(Some(&long)).unwrap_err().field(),
            Some("item")
        );
        assert!(Params::parse(Some(&"a=b&".repeat(2000))).is_err());
        let p = Params::parse(Some("site=a,%20b,&by_site=true")).unwrap();
        assert_eq!(p.list("site"), ["a", "b"]);
        assert!(p.flag("by_site").unwrap());
        assert_eq!(
            Params::parse(Some("by_site=yes"))
                .unwrap()
                .flag("by_site")
                .unwrap_err()
                .field(),
            Some("by_site")
        );
    }

    #[test]
    fn filters_name_what_is_wrong() {
        let sites = ["a".to_owned(), "b".to_owned()];
        let id = uuid::Uuid::nil();
        let p = Params::parse(Some("site=c")).unwrap();
        assert_eq!(p.pool(id, &sites).unwrap_err().field(), Some("site"));
        let p = Params::parse(Some("exclude=42")).unwrap();
        assert_eq!(p.pool(id, &sites).unwrap_err().field(), Some("exclude"));
        let good = format!("exclude=S-{}", "0a".repeat(12));
        let f = Params::parse(Some(&good))
            .unwrap()
            .pool(id, &sites)
            .unwrap();
        assert_eq!(f.exclude.len(), 1);
        assert!(f.sites.is_none());
    }
}
