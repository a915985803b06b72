//! Datasets on object storage: `s3://BUCKET/PREFIX` (the `object_store` crate's AWS backend).
//!
//! Credentials come from the standard AWS environment variables only (`AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY`, optionally `AWS_SESSION_TOKEN`; `AWS_REGION` or
//! `AWS_DEFAULT_REGION`; `AWS_ENDPOINT_URL` and `AWS_ALLOW_HTTP=true` for an S3-compatible
//! server). Without keys the URI is refused before any request, so a missing variable is a
//! clear error instead of a probe of the instance-metadata service. Objects are listed once
//! ([`Remote::list`]) and each table is downloaded when read, into a temporary folder that is
//! removed after it ([`Remote::download`]).

use std::path::Path;
use std::sync::Arc;

use futures::TryStreamExt;
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt};

use crate::DatasetError;

/// Whether `s` names a dataset by URI (`scheme://...`) rather than a local path.
pub fn is_uri(s: &str) -> bool {
    s.split_once("://").is_some_and(|(scheme, _)| {
        !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric())
    })
}

/// A bucket and prefix of an object store, with the runtime its requests run on.
pub struct Remote {
    store: Arc<dyn ObjectStore>,
    /// `s3://BUCKET`, for messages.
    base: String,
    prefix: ObjectPath,
    runtime: tokio::runtime::Runtime,
}

impl std::fmt::Debug for Remote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Remote({}/{})", self.base, self.prefix)
    }
}

impl Remote {
    /// Opens `s3://BUCKET[/PREFIX]` with the credentials of the environment.
    pub fn open(uri: &str) -> Result<Self, DatasetError> {
        let err = |problem: String| DatasetError::Object {
            uri: uri.to_string(),
            problem,
        };
        let Some(rest) = uri.strip_prefix("s3://") else {
            let scheme = uri.split("://").next().unwrap_or("");
            return Err(err(format!(
                "{scheme}:// is not supported: datasets are local paths or s3://BUCKET/PREFIX"
            )));
        };
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        if bucket.is_empty() {
            return Err(err("no bucket: expected s3://BUCKET/PREFIX".into()));
        }
        for var in ["AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY"] {
            if std::env::var(var).map_or(true, |v| v.is_empty()) {
                return Err(err(format!(
                    "missing credentials: {var} is not set (set AWS_ACCESS_KEY_ID and \
                     AWS_SECRET_ACCESS_KEY, and AWS_SESSION_TOKEN for temporary ones; \
                     AWS_ENDPOINT_URL and AWS_ALLOW_HTTP=true for an S3-compatible server)"
                )));
            }
        }
        let store = object_store::aws::AmazonS3Builder::from_env()
            .with_bucket_name(bucket)
            .build()
            .map_err(|e| err(e.to_string()))?;
        Self::with_store(Arc::new(store), &format!("s3://{bucket}"), prefix)
    }

    /// A remote on any store (tests use `object_store::memory::InMemory`); `base` names it in
    /// messages.
    pub fn with_store(
        store: Arc<dyn ObjectStore>,
        base: &str,
        prefix: &str,
    ) -> Result<Self, DatasetError> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| DatasetError::Object {
                uri: base.to_string(),
                problem: format!("cannot start the I/O runtime: {e}"),
            })?;
        Ok(Self {
            store,
            base: base.to_string(),
            prefix: ObjectPath::from(prefix.trim_matches('/')),
            runtime,
        })
    }

    /// The URI of `rel` (a path relative to the prefix; empty: the prefix itself).
    pub fn uri(&self, rel: &str) -> String {
        let mut s = format!("{}/{}", self.base, self.prefix);
        if !rel.is_empty() {
            if !s.ends_with('/') {
                s.push('/');
            }
            s.push_str(rel);
        }
        s
    }

    fn key(&self, rel: &str) -> ObjectPath {
        if self.prefix.as_ref().is_empty() {
            ObjectPath::from(rel)
        } else {
            ObjectPath::from(format!("{}/{rel}", self.prefix))
        }
    }

    /// Every object under the prefix, as paths relative to it ('/'-separated).
    pub fn list(&self) -> Result<Vec<String>, DatasetError> {
        let prefix = (!self.prefix.as_ref().is_empty()).then_some(&self.prefix);
        let metas: Vec<object_store::ObjectMeta> = self
            .runtime
            .block_on(self.store.list(prefix).try_collect())
            .map_err(|e| DatasetError::Object {
                uri: self.uri(""),
                problem: format!("listing failed: {e}"),
            })?;
        let strip = self.prefix.as_ref();
        Ok(metas
            .into_iter()
            .filter_map(|m| {
                let key = m.location.as_ref();
                let rel = if strip.is_empty() {
                    key
                } else {
                    key.strip_prefix(strip)?.strip_prefix('/')?
                };
                Some(rel.to_string())
            })
            .collect())
    }

    /// Downloads the objects `rels` (relative paths) into `dir`, each under its file name.
    pub fn download(&self, rels: &[String], dir: &Path) -> Result<(), DatasetError> {
        for rel in rels {
            let name = rel.rsplit('/').next().unwrap_or(rel);
            let bytes = self
                .runtime
                .block_on(async {
                    let got = self.store.get(&self.key(rel)).await?;
                    got.bytes().await
                })
                .map_err(|e| DatasetError::Object {
                    uri: self.uri(rel),
                    problem: format!("download failed: {e}"),
                })?;
            let path = dir.join(name);
            std::fs::write(&path, &bytes).map_err(|e| DatasetError::io(&path, e))?;
        }
        Ok(())
    }
}
