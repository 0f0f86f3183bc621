//! A route's query parameters as one typed struct: axum's `Query<T>` to parse it, utoipa's
//! `IntoParams` on the same struct for the OpenAPI document, and a parameter that does not parse
//! answered with the API's error (422, a sentence naming the parameter and what it must be), not
//! axum's plain-text 400. Checks of meaning (ranges, allowed words) stay with the handlers.

use axum::extract::rejection::QueryRejection;
use axum::extract::{FromRequestParts, Query};
use axum::http::request::Parts;
use axum::http::{StatusCode, Uri};
use serde::de::DeserializeOwned;
use utoipa::IntoParams;
use utoipa::openapi::RefOr;
use utoipa::openapi::path::{Parameter, ParameterIn};
use utoipa::openapi::schema::{Schema, SchemaType, Type};

use crate::http::ApiError;

/// The query string parsed into `T`; 422 with the parameter's name when it does not parse.
pub struct Params<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + IntoParams> FromRequestParts<S> for Params<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        match Query::<T>::try_from_uri(&parts.uri) {
            Ok(Query(params)) => Ok(Self(params)),
            Err(rejection) => Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                sentence(
                    &rejection,
                    &T::into_params(|| Some(ParameterIn::Query)),
                    &parts.uri,
                ),
            )),
        }
    }
}

/// What was wrong, in the API's words: `mode is required`, ``limit `ten` is not a whole
/// number``, from the parameter's name, its raw value and its type in the OpenAPI document.
fn sentence(rejection: &QueryRejection, params: &[Parameter], uri: &Uri) -> String {
    // axum keeps serde_path_to_error's error (the field's path and serde's own error) two
    // sources down; should that change, the sentence is axum's own.
    let Some(error) = std::error::Error::source(rejection)
        .and_then(std::error::Error::source)
        .and_then(|e| e.downcast_ref::<serde_path_to_error::Error<serde::de::value::Error>>())
    else {
        return rejection.body_text();
    };
    let name = error.path().iter().find_map(|segment| match segment {
        serde_path_to_error::Segment::Map { key } => Some(key.clone()),
        _ => None,
    });
    let Some(name) = name else {
        // A missing field is the struct's, not a field's, error: serde names it in backticks.
        let inner = error.inner().to_string();
        return match inner
            .strip_prefix("missing field `")
            .and_then(|rest| rest.strip_suffix('`'))
        {
            Some(field) => format!("{field} is required"),
            None => format!("the query string does not parse: {inner}"),
        };
    };
    let raw = Query::<Vec<(String, String)>>::try_from_uri(uri)
        .ok()
        .and_then(|Query(pairs)| pairs.into_iter().find(|(k, _)| *k == name))
        .map_or_else(String::new, |(_, v)| v);
    let what = params
        .iter()
        .find(|p| p.name == name)
        .and_then(|p| p.schema.as_ref())
        .and_then(|schema| match schema {
            RefOr::T(Schema::Object(o)) => Some(&o.schema_type),
            _ => None,
        })
        .and_then(|t| match t {
            SchemaType::Type(t) => Some(t),
            SchemaType::Array(types) => types.iter().find(|t| **t != Type::Null),
            SchemaType::AnyValue => None,
        });
    match what {
        Some(Type::Integer) => format!("{name} `{raw}` is not a whole number"),
        Some(Type::Number) => format!("{name} `{raw}` is not a number"),
        Some(Type::Boolean) => format!("{name} `{raw}` is not true or false"),
        _ => format!("{name} `{raw}` is not valid: {}", error.inner()),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

    use super::*;

    /// Whether the OpenAPI document says a parameter is required.
    fn required(params: &[Parameter], name: &str) -> bool {
        params
            .iter()
            .any(|p| p.name == name && matches!(p.required, utoipa::openapi::Required::True))
    }

    /// Parameters of each kind a route takes.
    #[derive(Debug, serde::Deserialize, IntoParams)]
    #[allow(dead_code)] // read through Debug only
    struct Example {
        /// Required.
        mode: String,
        /// A whole number.
        limit: Option<u32>,
        /// A number.
        from: Option<f64>,
    }

    async fn parse(query: &str) -> Result<Example, String> {
        let request = axum::http::Request::get(format!("/x?{query}"))
            .body(())
            .unwrap();
        let (mut parts, ()) = request.into_parts();
        match Params::<Example>::from_request_parts(&mut parts, &()).await {
            Ok(Params(e)) => Ok(e),
            Err(e) => {
                let response = axum::response::IntoResponse::into_response(e);
                assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
                let body = axum::body::to_bytes(response.into_body(), 4096)
                    .await
                    .unwrap();
                let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
                assert_eq!(v["code"], "invalid");
                Err(v["error"].as_str().unwrap().to_owned())
            }
        }
    }

    #[tokio::test]
    async fn a_bad_parameter_is_named_with_its_value_and_type() {
        let ok = parse("mode=tutorial&limit=5&from=1.5").await.unwrap();
        assert_eq!(
            (ok.mode.as_str(), ok.limit, ok.from),
            ("tutorial", Some(5), Some(1.5))
        );
        assert_eq!(parse("limit=5").await.unwrap_err(), "mode is required");
        assert_eq!(
            parse("mode=x&limit=ten").await.unwrap_err(),
            "limit `ten` is not a whole number"
        );
        assert_eq!(
            parse("mode=x&limit=-1").await.unwrap_err(),
            "limit `-1` is not a whole number"
        );
        assert_eq!(
            parse("mode=x&from=soon").await.unwrap_err(),
            "from `soon` is not a number"
        );
        let params = Example::into_params(|| Some(ParameterIn::Query));
        assert!(required(&params, "mode") && !required(&params, "limit"));
    }
}
