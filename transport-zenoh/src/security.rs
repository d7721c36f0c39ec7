//! How a run's Zenoh links are secured (docs/ZENOH.md, "Nobody gets in"): mutual TLS by
//! default, each side presenting a certificate of the run's CA whose common name is its role
//! (`plant`, `robot-<i>`, [`cotransport_certs`]), and Zenoh's access control keyed by that name,
//! with rules made for each run: robot `i`'s controller may receive only robot `i`'s state and
//! send only robot `i`'s command (its admission, history and liveliness keys with them); the
//! plant's session talks to each robot's identity on that robot's keys only. Access control
//! denies by default: a peer whose identity matches no subject (a plain TCP link, a TLS link
//! without a client certificate) is denied every message.
//!
//! Plain TCP is [`LinkSecurity::Insecure`], for `--insecure` only.

use cotransport_certs::{Role, RoleFiles};
use cotransport_iceoryx2::Domain;
use serde_json::{json, Value};

/// Every message kind Zenoh's access control filters.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// How a session's links are secured.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkSecurity {
    /// Plain TCP: any peer that reaches an endpoint is admitted and may read and publish every
    /// key (`--insecure`; docs/ZENOH.md says what that gives away).
    Insecure,
    /// Mutual TLS with `files`, and Zenoh's access control `acl` (its `access_control` table).
    MutualTls {
        /// The CA, this side's certificate and key.
        files: RoleFiles,
        /// The access control rules of this session.
        acl: Value,
    },
}

impl LinkSecurity {
    /// The plant's session: mutual TLS with the plant's `files`, robot `i`'s identity allowed on
    /// robot `i`'s keys only, for each robot of `robots` (1-based) bridged over Zenoh.
    pub fn plant(files: RoleFiles, domain: &Domain, robots: &[usize]) -> Self {
        let mut acl = Acl::default();
        for &robot in robots {
            acl.allow_on_robot(Role::Robot(robot), domain, robot);
        }
        LinkSecurity::MutualTls { files, acl: acl.into_json() }
    }

    /// Robot `robot`'s controller's session: mutual TLS with its `files`, the plant's identity
    /// allowed on this robot's keys and the plant's token only.
    pub fn controller(files: RoleFiles, domain: &Domain, robot: usize) -> Self {
        let mut acl = Acl::default();
        acl.allow_on_robot(Role::Plant, domain, robot);
        LinkSecurity::MutualTls { files, acl: acl.into_json() }
    }

    /// The session configuration's `(key, JSON5 value)` pairs for this security.
    pub(crate) fn config_entries(&self) -> Vec<(&'static str, String)> {
        let LinkSecurity::MutualTls { files, acl } = self else { return Vec::new() };
        let path = |p: &std::path::Path| Value::String(p.display().to_string()).to_string();
        vec![
            ("transport/link/tls/root_ca_certificate", path(&files.ca)),
            ("transport/link/tls/listen_certificate", path(&files.cert)),
            ("transport/link/tls/listen_private_key", path(&files.key)),
            ("transport/link/tls/connect_certificate", path(&files.cert)),
            ("transport/link/tls/connect_private_key", path(&files.key)),
            // The listener requires and verifies the peer's certificate (TLS 1.3).
            ("transport/link/tls/enable_mtls", "true".into()),
            // The connecting side checks the listener's name against its certificate's.
            ("transport/link/tls/verify_name_on_connect", "true".into()),
            // A link whose certificate expires is closed, not kept.
            ("transport/link/tls/close_link_on_expiration", "true".into()),
            ("access_control", acl.to_string()),
        ]
    }
}

/// An access control table under construction: deny by default, one subject per identity.
#[derive(Default)]
struct Acl {
    rules: Vec<Value>,
    subjects: Vec<Value>,
    policies: Vec<Value>,
}

impl Acl {
    /// Lets `who` (its certificate's common name, over TLS) do everything on robot `robot`'s
    /// keys, and only the liveliness of the plant's token besides.
    fn allow_on_robot(&mut self, who: Role, domain: &Domain, robot: usize) {
        let (subject, own, plant) =
            (who.name(), format!("{}-robot-{robot}", who.name()), format!("{}-plant-{robot}", who.name()));
        self.rules.push(json!({
            "id": own,
            "messages": ALL_MESSAGES,
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": [format!("cotransport/{}/robot/{robot}/**", domain.id())],
        }));
        self.rules.push(json!({
            "id": plant,
            "messages": ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"],
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": [crate::plant_key(domain)],
        }));
        if !self.subjects.iter().any(|s| s["id"] == subject.as_str()) {
            self.subjects.push(json!({
                "id": subject,
                "cert_common_names": [who.name()],
                "link_protocols": ["tls"],
            }));
        }
        self.policies.push(json!({ "rules": [own, plant], "subjects": [subject] }));
    }

    fn into_json(self) -> Value {
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": self.rules,
            "subjects": self.subjects,
            "policies": self.policies,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files() -> RoleFiles {
        RoleFiles { ca: "/c/ca.pem".into(), cert: "/c/plant.pem".into(), key: "/c/plant.key".into() }
    }

    /// The plant's rules name each robot's identity on that robot's keys only, and deny the
    /// rest.
    #[test]
    fn each_identity_is_allowed_on_its_own_robot_only() {
        let d = Domain::named("acl1").unwrap();
        let LinkSecurity::MutualTls { acl, .. } = LinkSecurity::plant(files(), &d, &[2, 3]) else { panic!() };
        assert_eq!(acl["default_permission"], "deny");
        let policy = |subject: &str| -> Vec<String> {
            let p = acl["policies"].as_array().unwrap().iter().find(|p| p["subjects"][0] == subject).unwrap();
            let rules: Vec<&str> = p["rules"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|r| rules.contains(&r["id"].as_str().unwrap()))
                .flat_map(|r| r["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_string()))
                .collect()
        };
        assert_eq!(policy("robot-2"), ["cotransport/acl1/robot/2/**", "cotransport/acl1/plant"]);
        assert_eq!(policy("robot-3"), ["cotransport/acl1/robot/3/**", "cotransport/acl1/plant"]);
        assert!(acl["subjects"].as_array().unwrap().iter().all(|s| s["link_protocols"] == json!(["tls"])));
        let LinkSecurity::MutualTls { acl, .. } = LinkSecurity::controller(files(), &d, 2) else { panic!() };
        assert_eq!(acl["subjects"][0]["cert_common_names"], json!(["plant"]));
        assert_eq!(acl["rules"][0]["key_exprs"], json!(["cotransport/acl1/robot/2/**"]));
    }
}
