//! Zenoh access control by certificate name: what each party may put, declare and query.
//!
//! A device (`site/device`) may publish only its own `trace` and `event`, declare only its own
//! `state` and `cmd` queryables and `alive` token, and answer only its own queries. It may
//! query `trial` keys of its site, which only the server answers: an offer in another device's
//! name is refused there by its seal and counted, rather than dropped unseen. Only the server (`server.site`) may declare `*/trial`, send
//! commands and read `state`. Everything not allowed is denied, so a peer whose certificate
//! names nobody we know can connect (TLS lets it: it holds a site certificate) but do nothing.
//!
//! A site's router (`router.site`) sits between devices and the server once sites are linked:
//! it admits each device as the server does, and the server and the devices admit the router
//! on their side for the whole site's key space, since the router is where the device's name
//! is checked and the seals say who sent what.
//!
//! The policy is zenoh's `access_control` block (rules, subjects, policies); zenoh reads it
//! when the session opens, so the server reopens its session when the enrolled devices change
//! (`server/src/link/session.rs`). In the seconds between, revocation is enforced end to end,
//! by the sealed messages.

use protocol::keys::{PREFIX, leaf};
use protocol::sealed::{device_name, router_name, server_name};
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
    /// A site server: each enrolled device of the served sites, by name, and the sites'
    /// routers, which carry the devices' traffic once a router sits between.
    ///
    /// With `central`, the server also offers its site's study records to the coordinating
    /// centre (`central.{hub}`, directly or through the site's router): it may query only
    /// `nmt/fed/v1/{site}/record` and hear only central's queryable and answers there.
    Server {
        devices: Vec<(String, String)>,
        central: Option<CentralPeer>,
    },
    /// A gateway: only its site's server, or the site's router on the server's way, may reach
    /// it.
    Device { site: String, device: String },
    /// A site's router: each enrolled device by name, as the server admits them, and the
    /// site's server. The router checks what it can see, the device's certificate name; the
    /// seals are checked end to end by the server and the devices.
    ///
    /// With `uplink` (a hub's id), the router also carries the site server's study records
    /// to the study's aggregator router (`router.{hub}`), on the site's own federation key
    /// only: nothing of the device key space crosses the uplink.
    Router {
        site: String,
        devices: Vec<(String, String)>,
        uplink: Option<String>,
    },
    /// A multi-site study's aggregator router (`router.{hub}`, certified by the federation's
    /// authority): each site's server, or the site's router, may offer records on that site's
    /// own `nmt/fed/v1/{site}/record` only, and central (`central.{hub}`) may answer them. No
    /// other key is admitted, so no device traffic can cross it.
    Aggregator { hub: String, sites: Vec<String> },
    /// The coordinating centre of multi-site studies: each registered site's server, and the
    /// site's router that carries it, may offer records on that site's own
    /// `nmt/fed/v1/{site}/record` and hear central's answers there, and nothing else. The device
    /// key space is not admitted at all.
    ///
    /// The study's aggregator router (`router.{hub}`), carrying every site, is admitted on
    /// each registered site's key too; the seal under the site's registered key is what
    /// central believes, whichever link carried it.
    Central { hub: String, sites: Vec<String> },
}

/// The coordinating centre a site server offers its records to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CentralPeer {
    /// The hub's id: central's certificate names `central.{hub}`.
    pub hub: String,
    /// The site whose records the server offers (`nmt/fed/v1/{site}/record`).
    pub site: String,
}

/// The rules, subjects and policies of an `access_control` block being built.
#[derive(Default)]
struct Acl {
    rules: Vec<Value>,
    subjects: Vec<Value>,
    policies: Vec<Value>,
}

impl Acl {
    /// What one enrolled device may send, and what may be sent to it.
    fn device(&mut self, site: &str, device: &str) {
        let id = device_name(site, device);
        let own = |l: &str| format!("{PREFIX}/{site}/{device}/{l}");
        let mut ids = Vec::new();
        let mut rule = |suffix: &str, flow: &str, messages: &[&str], keys: Vec<String>| {
            let rid = format!("{id} {suffix}");
            self.rules.push(json!({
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
        // Offers on another device's `trial` key can only reach the server (only it may
        // declare `trial`), which refuses them by their seal and counts them (`wrong_signer`):
        // a trainer run under the wrong name is seen, not silent.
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
        // What the server sends a device: its declarations, queries and acks, all within the
        // device's site. Other devices' traffic never reaches it, since it may not subscribe.
        rule(
            "hears its site",
            "egress",
            BETWEEN_SERVER_AND_DEVICE,
            vec![format!("{PREFIX}/{site}/**")],
        );
        self.subjects
            .push(json!({ "id": id, "cert_common_names": [id] }));
        self.policies
            .push(json!({ "id": id, "rules": ids, "subjects": [id] }));
    }

    /// `name` may exchange everything of `site`'s key space, both ways.
    fn whole_site(&mut self, name: &str, site: &str, why: &str) {
        let rid = format!("{name} {why}");
        self.rules.push(json!({
            "id": rid,
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": BETWEEN_SERVER_AND_DEVICE,
            "key_exprs": [format!("{PREFIX}/{site}/**")],
        }));
        self.subjects
            .push(json!({ "id": name, "cert_common_names": [name] }));
        self.policies
            .push(json!({ "id": name, "rules": [rid], "subjects": [name] }));
    }
}

impl Acl {
    /// Gives `name` the rules `ids`: joins its policy when it has one already (a router that
    /// carries devices and federation both), or makes its subject and policy.
    fn grant(&mut self, name: &str, ids: Vec<String>) {
        if let Some(p) = self.policies.iter_mut().find(|p| p["id"] == json!(name)) {
            if let Some(r) = p["rules"].as_array_mut() {
                r.extend(ids.into_iter().map(Value::from));
            }
            return;
        }
        self.subjects
            .push(json!({ "id": name, "cert_common_names": [name] }));
        self.policies
            .push(json!({ "id": name, "rules": ids, "subjects": [name] }));
    }

    fn rule(&mut self, id: String, flow: &str, messages: &[&str], key: String) -> String {
        self.rules.push(json!({
            "id": id,
            "permission": "allow",
            "flows": [flow],
            "messages": messages,
            "key_exprs": [key],
        }));
        id
    }

    /// `name` may offer records on `site`'s federation key and hear the answers (the side
    /// towards central sees `name` as one of the site's, or the router that carries them).
    fn federated_site(&mut self, name: &str, site: &str) {
        let key = format!("{}/{site}/{}", protocol::fed::PREFIX, protocol::fed::RECORD);
        let offers = self.rule(
            format!("{name} offers {site}'s records"),
            "ingress",
            &["query"],
            key.clone(),
        );
        let hears = self.rule(
            format!("{name} hears central for {site}"),
            "egress",
            &["declare_queryable", "reply"],
            key,
        );
        self.grant(name, vec![offers, hears]);
    }

    /// `site`'s records may be offered to `name` on the site's federation key, and its answers
    /// heard: the mirror of [`Acl::federated_site`], on the site's side (`name` is central, or
    /// the router towards it).
    fn offers_to(&mut self, name: &str, site: &str) {
        let key = format!("{}/{site}/{}", protocol::fed::PREFIX, protocol::fed::RECORD);
        let takes = self.rule(
            format!("{name} takes {site}'s records"),
            "egress",
            &["query"],
            key.clone(),
        );
        let answers = self.rule(
            format!("{name} answers {site}'s records"),
            "ingress",
            &["declare_queryable", "reply"],
            key,
        );
        self.grant(name, vec![takes, answers]);
    }
}

impl AccessPolicy {
    /// zenoh's `access_control` object, as JSON text.
    pub fn to_json(&self) -> String {
        let mut acl = Acl::default();
        match self {
            AccessPolicy::Server { devices, central } => {
                for (site, device) in devices {
                    acl.device(site, device);
                }
                let sites: std::collections::BTreeSet<&str> =
                    devices.iter().map(|(s, _)| s.as_str()).collect();
                for site in sites {
                    acl.whole_site(&router_name(site), site, "carries its site");
                }
                if let Some(c) = central {
                    acl.offers_to(&protocol::sealed::central_name(&c.hub), &c.site);
                    acl.offers_to(&router_name(&c.site), &c.site);
                    // The study's aggregator router, when the site reaches it directly.
                    acl.offers_to(&router_name(&c.hub), &c.site);
                }
            }
            AccessPolicy::Device { site, device } => {
                // Routed messages only ever concern this device: the server's seal is what
                // lets them act.
                let _ = device;
                acl.whole_site(&server_name(site), site, "reaches the device");
                acl.whole_site(&router_name(site), site, "carries the server's messages");
            }
            AccessPolicy::Router {
                site,
                devices,
                uplink,
            } => {
                for (s, device) in devices.iter().filter(|(s, _)| s == site) {
                    acl.device(s, device);
                }
                acl.whole_site(&server_name(site), site, "serves the site");
                if let Some(hub) = uplink {
                    acl.federated_site(&server_name(site), site);
                    acl.offers_to(&router_name(hub), site);
                }
            }
            AccessPolicy::Aggregator { hub, sites } => {
                for site in sites {
                    acl.federated_site(&server_name(site), site);
                    acl.federated_site(&router_name(site), site);
                    acl.offers_to(&protocol::sealed::central_name(hub), site);
                }
            }
            AccessPolicy::Central { hub, sites } => {
                for site in sites {
                    acl.federated_site(&server_name(site), site);
                    acl.federated_site(&router_name(site), site);
                    acl.federated_site(&router_name(hub), site);
                }
            }
        }
        let acl: Value = json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": acl.rules,
            "subjects": acl.subjects,
            "policies": acl.policies,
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
            central: None,
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        assert_eq!(v["default_permission"], "deny");
        // The two devices, and the site's router.
        assert_eq!(v["subjects"].as_array().unwrap().len(), 3);
        assert_eq!(v["subjects"][2]["cert_common_names"][0], "router.demo");
        assert_eq!(v["subjects"][0]["cert_common_names"][0], "demo/arm-1");
        let puts = &v["rules"][0];
        assert_eq!(puts["key_exprs"][0], "nmt/v1/demo/arm-1/trace");
        // zenoh accepts it.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    #[test]
    fn a_router_policy_admits_its_sites_devices_and_server_only() {
        let p = AccessPolicy::Router {
            site: "demo".into(),
            devices: vec![
                ("demo".into(), "arm-1".into()),
                ("other".into(), "arm-9".into()),
            ],
            uplink: None,
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        let names: Vec<&str> = v["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["cert_common_names"][0].as_str().unwrap())
            .collect();
        assert_eq!(names, ["demo/arm-1", "server.demo"]);
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
        // The server and the gateways admit the site's router.
        let s = AccessPolicy::Server {
            devices: vec![("demo".into(), "arm-1".into())],
            central: None,
        };
        assert!(s.to_json().contains("\"router.demo\""));
        let d = AccessPolicy::Device {
            site: "demo".into(),
            device: "arm-1".into(),
        };
        assert!(d.to_json().contains("\"router.demo\""));
        assert!(d.to_json().contains("\"server.demo\""));
    }

    #[test]
    fn a_federated_server_offers_to_central_on_its_own_key_only() {
        let p = AccessPolicy::Server {
            devices: vec![("site-a".into(), "arm-1".into())],
            central: Some(CentralPeer {
                hub: "hub".into(),
                site: "site-a".into(),
            }),
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        let names: Vec<&str> = v["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["cert_common_names"][0].as_str().unwrap())
            .collect();
        // The router's subject is not repeated: its federation rules join its policy.
        assert_eq!(
            names,
            ["site-a/arm-1", "router.site-a", "central.hub", "router.hub"]
        );
        let rules = v["rules"].as_array().unwrap();
        let central: Vec<&Value> = rules
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with("central.hub"))
            .collect();
        assert_eq!(central.len(), 2);
        for r in &central {
            assert_eq!(r["key_exprs"], json!(["nmt/fed/v1/site-a/record"]));
        }
        let router = v["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == "router.site-a")
            .unwrap();
        assert_eq!(router["rules"].as_array().unwrap().len(), 3);
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    #[test]
    fn central_admits_each_site_on_its_own_federation_key_only() {
        let p = AccessPolicy::Central {
            hub: "hub".into(),
            sites: vec!["site-a".into(), "site-b".into()],
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        assert_eq!(v["default_permission"], "deny");
        let names: Vec<&str> = v["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["cert_common_names"][0].as_str().unwrap())
            .collect();
        assert_eq!(
            names,
            [
                "server.site-a",
                "router.site-a",
                "router.hub",
                "server.site-b",
                "router.site-b"
            ]
        );
        // The aggregator's one policy holds both sites' rules.
        let agg = v["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == "router.hub")
            .unwrap();
        assert_eq!(agg["rules"].as_array().unwrap().len(), 4);
        for rule in v["rules"].as_array().unwrap() {
            let keys = rule["key_exprs"].as_array().unwrap();
            assert_eq!(keys.len(), 1);
            let key = keys[0].as_str().unwrap();
            assert!(key.starts_with("nmt/fed/v1/site-"), "{key}");
            assert!(!key.contains('*'), "{key}");
        }
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    /// Every key a policy's rules name.
    fn keys(p: &AccessPolicy) -> Vec<String> {
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        v["rules"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r["key_exprs"].as_array().unwrap().clone())
            .map(|k| k.as_str().unwrap().to_owned())
            .collect()
    }

    #[test]
    fn a_site_routers_uplink_carries_its_sites_records_and_nothing_else() {
        let p = AccessPolicy::Router {
            site: "site-a".into(),
            devices: vec![("site-a".into(), "arm-1".into())],
            uplink: Some("hub".into()),
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        let uplink: Vec<&Value> = v["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with("router.hub"))
            .collect();
        assert_eq!(uplink.len(), 2);
        for r in uplink {
            assert_eq!(r["key_exprs"], json!(["nmt/fed/v1/site-a/record"]));
        }
        // The server keeps one subject, with its site's keys and its federation key.
        let server = v["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == "server.site-a")
            .unwrap();
        assert_eq!(server["rules"].as_array().unwrap().len(), 3);
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    #[test]
    fn an_aggregator_admits_each_site_on_its_own_key_and_central_on_all() {
        let p = AccessPolicy::Aggregator {
            hub: "hub".into(),
            sites: vec!["site-a".into(), "site-b".into(), "site-c".into()],
        };
        let v: Value = serde_json::from_str(&p.to_json()).unwrap();
        assert_eq!(v["default_permission"], "deny");
        for k in keys(&p) {
            assert!(
                k.starts_with("nmt/fed/v1/site-") && k.ends_with("/record") && !k.contains('*'),
                "{k}"
            );
        }
        let policy = |name: &str| -> Vec<String> {
            let pol = v["policies"]
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["id"] == json!(name))
                .unwrap();
            pol["rules"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r.as_str().unwrap().to_owned())
                .collect()
        };
        assert!(policy("server.site-b").iter().all(|r| r.contains("site-b")));
        assert!(policy("router.site-a").iter().all(|r| r.contains("site-a")));
        assert_eq!(policy("central.hub").len(), 6);
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
    }

    #[test]
    fn an_empty_server_policy_still_parses() {
        let p = AccessPolicy::Server {
            devices: vec![],
            central: None,
        };
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &p.to_json()).unwrap();
        let d = AccessPolicy::Device {
            site: "demo".into(),
            device: "arm-1".into(),
        };
        c.insert_json5("access_control", &d.to_json()).unwrap();
    }
}
