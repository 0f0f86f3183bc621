//! Where recordings go: a folder (`file:///path`) or an S3 bucket (`s3://bucket/prefix`, its
//! endpoint and credentials from the usual `AWS_*` variables), both through `object_store`.

use std::sync::Arc;

use object_store::ObjectStore;

use crate::Failure;

/// The object store `url` names.
pub fn open(url: &str) -> Result<Arc<dyn ObjectStore>, Failure> {
    let parsed =
        url::Url::parse(url).map_err(|e| Failure::Config(format!("the store URL {url:?}: {e}")))?;
    match parsed.scheme() {
        "file" => {
            let path = parsed
                .to_file_path()
                .map_err(|()| Failure::Config(format!("the store URL {url:?} is not a path")))?;
            std::fs::create_dir_all(&path).map_err(|e| {
                Failure::Config(format!("the store's folder {}: {e}", path.display()))
            })?;
            let store = object_store::local::LocalFileSystem::new_with_prefix(&path)?;
            Ok(Arc::new(store))
        }
        "s3" => {
            let bucket = parsed
                .host_str()
                .filter(|b| !b.is_empty())
                .ok_or_else(|| Failure::Config(format!("the store URL {url:?} names no bucket")))?;
            let store = object_store::aws::AmazonS3Builder::from_env()
                .with_bucket_name(bucket)
                .build()?;
            let prefix = parsed.path().trim_matches('/');
            if prefix.is_empty() {
                Ok(Arc::new(store))
            } else {
                Ok(Arc::new(object_store::prefix::PrefixStore::new(
                    store, prefix,
                )))
            }
        }
        other => Err(Failure::Config(format!(
            "the store URL {url:?}: {other}:// is not a store the hub knows (file:// or s3://)"
        ))),
    }
}
