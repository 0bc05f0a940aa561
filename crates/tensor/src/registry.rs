//! A named registry of component factories: how poco's component crates let code outside them
//! add an implementation that a config file can then name.
//!
//! Each component crate (fusion, tactile encoders, point-cloud encoders, action generators)
//! keeps one `Registry` of its factories, seeded with its built-in kinds. A config section
//! names a kind (`[fusion] kind = "gated_sum"`); validation and building look the name up
//! here, so a research project adds a fusion by registering it at start-up — no edit of the
//! crates that compose a policy.
//!
//! ```
//! use std::sync::Arc;
//! use poco_tensor::registry::Registry;
//!
//! trait Greeter: Send + Sync {
//!     fn greet(&self) -> String;
//! }
//! struct Hello;
//! impl Greeter for Hello {
//!     fn greet(&self) -> String {
//!         "hello".into()
//!     }
//! }
//!
//! let registry: Registry<dyn Greeter> = Registry::new("greeter");
//! registry.register("hello", Arc::new(Hello)).unwrap();
//! assert_eq!(registry.get("hello").unwrap().greet(), "hello");
//! assert!(registry.register("hello", Arc::new(Hello)).is_err()); // names are unique
//! assert_eq!(registry.names(), vec!["hello".to_string()]);
//! assert!(registry.unknown("howdy").contains("allowed: hello"));
//! ```

use std::sync::{Arc, RwLock};

/// Factories by name, in registration order (built-ins first).
pub struct Registry<T: ?Sized + Send + Sync> {
    what: &'static str,
    entries: RwLock<Vec<(String, Arc<T>)>>,
}

impl<T: ?Sized + Send + Sync> Registry<T> {
    /// An empty registry of `what` (a noun for messages: `"fusion"`, `"tactile encoder"`).
    pub const fn new(what: &'static str) -> Self {
        Self {
            what,
            entries: RwLock::new(Vec::new()),
        }
    }

    /// What the registry holds, for messages.
    pub fn what(&self) -> &'static str {
        self.what
    }

    /// Adds `factory` under `name`. Refused (with a message naming it) when the name is empty,
    /// not `snake_case`-like (`[a-z0-9_-]`), or already taken.
    pub fn register(&self, name: &str, factory: Arc<T>) -> Result<(), String> {
        self.check_name(name)?;
        let mut entries = self.entries.write().unwrap_or_else(|e| e.into_inner());
        if entries.iter().any(|(n, _)| n == name) {
            return Err(format!(
                "a {} named `{name}` is already registered",
                self.what
            ));
        }
        entries.push((name.to_string(), factory));
        Ok(())
    }

    /// Adds `factory` under `name`, replacing (in place) the factory registered under that
    /// name before, if any. Refused for a name [`Registry::register`] refuses.
    pub fn replace(&self, name: &str, factory: Arc<T>) -> Result<(), String> {
        self.check_name(name)?;
        let mut entries = self.entries.write().unwrap_or_else(|e| e.into_inner());
        match entries.iter_mut().find(|(n, _)| n == name) {
            Some((_, f)) => *f = factory,
            None => entries.push((name.to_string(), factory)),
        }
        Ok(())
    }

    fn check_name(&self, name: &str) -> Result<(), String> {
        let valid = !name.is_empty()
            && name
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
        if valid {
            Ok(())
        } else {
            Err(format!(
                "{} name `{name}`: use lower-case letters, digits, `_` or `-`",
                self.what
            ))
        }
    }

    /// The factory registered as `name`.
    pub fn get(&self, name: &str) -> Option<Arc<T>> {
        let entries = self.entries.read().unwrap_or_else(|e| e.into_inner());
        entries
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, f)| Arc::clone(f))
    }

    /// Whether `name` is registered.
    pub fn contains(&self, name: &str) -> bool {
        self.get(name).is_some()
    }

    /// Every registered name, in registration order.
    pub fn names(&self) -> Vec<String> {
        let entries = self.entries.read().unwrap_or_else(|e| e.into_inner());
        entries.iter().map(|(n, _)| n.clone()).collect()
    }

    /// Every (name, factory) pair, in registration order.
    pub fn entries(&self) -> Vec<(String, Arc<T>)> {
        let entries = self.entries.read().unwrap_or_else(|e| e.into_inner());
        entries.clone()
    }

    /// The message for a name that is not registered: `unknown <what> `name`; allowed: …`.
    pub fn unknown(&self, name: &str) -> String {
        format!(
            "unknown {} `{name}`; allowed: {}",
            self.what,
            self.names().join(", ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_keep_registration_order_and_bad_names_are_refused() {
        let r: Registry<str> = Registry::new("thing");
        r.register("b", Arc::from("B")).unwrap();
        r.register("a", Arc::from("A")).unwrap();
        assert_eq!(r.names(), ["b", "a"]);
        assert_eq!(&*r.get("a").unwrap(), "A");
        assert!(r.get("c").is_none());
        for bad in ["", "Upper", "with space", "dot.ted"] {
            let e = r.register(bad, Arc::from("x")).unwrap_err();
            assert!(e.contains("thing name"), "{e}");
        }
        let e = r.register("a", Arc::from("again")).unwrap_err();
        assert!(e.contains("already registered"), "{e}");
        assert_eq!(r.unknown("z"), "unknown thing `z`; allowed: b, a");
        // `replace` swaps the factory in place (the order stays) and checks names the same way.
        r.replace("b", Arc::from("B2")).unwrap();
        r.replace("c", Arc::from("C")).unwrap();
        assert_eq!(r.names(), ["b", "a", "c"]);
        assert_eq!(&*r.get("b").unwrap(), "B2");
        assert!(
            r.replace("Upper", Arc::from("x"))
                .unwrap_err()
                .contains("thing name")
        );
    }
}
