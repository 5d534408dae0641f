//! Zenoh access control by certificate name: what each party may put, declare and query.
//!
//! A device (`site/device`) may publish only its own `trace` and `event`, declare only its own
//! `state` and `cmd` queryables and `alive` token, and answer only its own queries. It may
//! query `trial` keys of its site, which only the server answers: an offer in another device's
//! name is refused there by its seal and counted, rather than dropped unseen. Only the server (`server.site`) may declare `*/trial`, send
//! commands and read `state`. Everything not allowed is denied, so a peer whose certificate
//! names nobody we know can connect (TLS lets it: it holds a site certificate) but do nothing.
//!
//! The policy is zenoh's `access_control` block (rules, subjects, policies); zenoh reads it
//! when the session opens, so the server reopens its session when the enrolled devices change
//! (`server/src/link/session.rs`). In the seconds between, revocation is enforced end to end,
//! by the sealed messages.

use protocol::keys::{PREFIX, leaf};
use protocol::sealed::{device_name, server_name};
use serde_json::{Value, json};

/// Every kind of message a server and a device exchange (zenoh's ACL names, less `delete`).
const BETWEEN_SERVER_AND_DEVICE: &[&str] = &[
    "put",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// Whose messages this session accepts, and on which keys.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AccessPolicy {
    /// A site server: each enrolled device of the served sites, by name.
    Server { devices: Vec<(String, String)> },
    /// A gateway that listens: only its site's server may reach it.
    Device { site: String, device: String },
}

impl AccessPolicy {
    /// zenoh's `access_control` object, as JSON text.
    pub fn to_json(&self) -> String {
        let mut rules = Vec::new();
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        match self {
            AccessPolicy::Server { devices } => {
                for (site, device) in devices {
                    let id = device_name(site, device);
                    let own = |l: &str| format!("{PREFIX}/{site}/{device}/{l}");
                    let site_all = format!("{PREFIX}/{site}/**");
                    let mut ids = Vec::new();
                    let mut rule =
                        |suffix: &str, flow: &str, messages: &[&str], keys: Vec<String>| {
                            let rid = format!("{id} {suffix}");
                            rules.push(json!({
                                "id": rid,
                                "permission": "allow",
                                "flows": [flow],
                                "messages": messages,
                                "key_exprs": keys,
                            }));
                            ids.push(rid);
                        };
                    rule(
                        "publishes",
                        "ingress",
                        &["put"],
                        vec![own(leaf::TRACE), own(leaf::EVENT)],
                    );
                    rule(
                        "declares",
                        "ingress",
                        &["declare_queryable"],
                        vec![own(leaf::STATE), own(leaf::CMD)],
                    );
                    rule(
                        "is alive",
                        "ingress",
                        &["liveliness_token"],
                        vec![own(leaf::ALIVE)],
                    );
                    // Offers on another device's `trial` key can only reach the server (only it
                    // may declare `trial`), which refuses them by their seal and counts them
                    // (`wrong_signer`): a trainer run under the wrong name is seen, not silent.
                    rule(
                        "offers trials",
                        "ingress",
                        &["query"],
                        vec![format!("{PREFIX}/{site}/*/{}", leaf::TRIAL)],
                    );
                    rule(
                        "answers",
                        "ingress",
                        &["reply"],
                        vec![own(leaf::STATE), own(leaf::CMD)],
                    );
                    // What the server sends a device: its declarations, queries and acks, all
                    // within the device's site. Other devices' traffic never reaches it, since
                    // it may not subscribe.
                    rule(
                        "hears its site",
                        "egress",
                        BETWEEN_SERVER_AND_DEVICE,
                        vec![site_all],
                    );
                    subjects.push(json!({ "id": id, "cert_common_names": [id] }));
                    policies.push(json!({ "id": id, "rules": ids, "subjects": [id] }));
                }
            }
            AccessPolicy::Device { site, device } => {
                let id = server_name(site);
                // Routed messages only ever concern this device, but a listening gateway may
                // be reached by the server alone.
                let _ = device;
                rules.push(json!({
                    "id": "server reaches the device",
                    "permission": "allow",
                    "flows": ["ingress", "egress"],
                    "messages": BETWEEN_SERVER_AND_DEVICE,
                    "key_exprs": [format!("{PREFIX}/{site}/**")],
                }));
                subjects.push(json!({ "id": id, "cert_common_names": [id] }));
                policies.push(json!({
                    "id": id,
                    "rules": ["server reaches the device"],
                    "subjects": [id],
                }));
            }
        }
        let acl: Value = json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        });
        acl.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_server_policy_names_each_device_and_denies_the_rest() {
        let p = AccessPolicy::Server {
            devices: vec![
                ("demo".into(), "arm-1".into()),
                ("demo".into(), "ankle-1".into()),
            ],
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        assert_eq!(v["default_permission"], "deny");
        assert_eq!(v["subjects"].as_array().unwrap().len(), 2);
        assert_eq!(v["subjects"][0]["cert_common_names"][0], "demo/arm-1");
        let puts = &v["rules"][0];
        assert_eq!(puts["key_exprs"][0], "nmt/v1/demo/arm-1/trace");
        // zenoh accepts it.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    #[test]
    fn an_empty_server_policy_still_parses() {
        let p = AccessPolicy::Server { devices: vec![] };
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
        let d = AccessPolicy::Device {
            site: "demo".into(),
            device: "arm-1".into(),
        };
        c.insert_json5("access_control", &d.to_json()).unwrap();
    }
}
