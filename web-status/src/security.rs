//! Who may do what, and how much: a bearer token for control and downloads, per-client
//! token-bucket rate limits, and the request-size bound (applied as a layer in [`crate::http`]).
//!
//! The token is compared in constant time and never logged; without one configured the
//! guarded routes refuse everyone, so a fresh install exposes no control by accident.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::{Mutex, PoisonError};
use std::time::Instant;

use axum::extract::{ConnectInfo, Request};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::error::ErrorBody;

/// Clients tracked per limiter; beyond it, idle buckets are forgotten (a full bucket is the
/// same as none).
const MAX_CLIENTS: usize = 4096;

/// A per-client token bucket: `rate` requests a second, bursts of up to `rate` (at least 1).
#[derive(Debug)]
pub struct RateLimiter {
    rate_per_s: f64,
    burst: f64,
    buckets: Mutex<HashMap<IpAddr, (f64, Instant)>>,
}

impl RateLimiter {
    /// `rate_per_s` requests a second per client.
    #[must_use]
    pub fn new(rate_per_s: f64) -> Self {
        Self {
            rate_per_s,
            burst: rate_per_s.max(1.0),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes one token for `client` at `now`; on refusal, the seconds until one is available.
    ///
    /// # Errors
    /// The wait, when the bucket is empty.
    pub fn take(&self, client: IpAddr, now: Instant) -> Result<(), f64> {
        let mut buckets = self.buckets.lock().unwrap_or_else(PoisonError::into_inner);
        if buckets.len() >= MAX_CLIENTS && !buckets.contains_key(&client) {
            let (rate, burst) = (self.rate_per_s, self.burst);
            buckets.retain(|_, (tokens, at)| {
                *tokens + now.duration_since(*at).as_secs_f64() * rate < burst
            });
        }
        let (tokens, at) = buckets.entry(client).or_insert((self.burst, now));
        *tokens =
            (*tokens + now.duration_since(*at).as_secs_f64() * self.rate_per_s).min(self.burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err((1.0 - *tokens) / self.rate_per_s)
        }
    }
}

/// The service's access policy.
#[derive(Debug)]
pub struct Security {
    token: Option<String>,
    /// Whether the read-only routes need the token too.
    pub protect_status: bool,
    /// The status routes' limiter.
    pub status_limit: RateLimiter,
    /// The control, download, export and summary routes' limiter.
    pub heavy_limit: RateLimiter,
    /// The recordings list and info routes' limiter (each is a query a station answers).
    pub recordings_limit: RateLimiter,
    /// Every client's recordings reads together (list, info, summary, plot): what all of them
    /// may ask the stations a second, so that many clients do not add up to a flood.
    pub recordings_total: RateLimiter,
    /// Whether the read-only recordings routes (list, info, summary, plot) are open without
    /// the token (`auth.open_recordings`); download and CSV always need it.
    pub open_recordings: bool,
}

/// The client a rate limit counts: its address, except that every loopback address is one
/// client (`127.0.0.2` is the same host as `127.0.0.1`) and an IPv6 client is its /64 (one
/// host commonly holds a whole /64). An IPv4-mapped IPv6 address is its IPv4 address.
#[must_use]
pub fn client_key(ip: IpAddr) -> IpAddr {
    let ip = match ip {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
        v4 => v4,
    };
    match ip {
        IpAddr::V4(v4) if v4.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(v6) if v6.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(v6) => {
            let s = v6.segments();
            IpAddr::V6(std::net::Ipv6Addr::new(s[0], s[1], s[2], s[3], 0, 0, 0, 0))
        }
        v4 => v4,
    }
}

/// Whether a `Host` header names this machine's loopback (`localhost`, `127.0.0.1`,
/// `[::1]`, with any port): checked while the service listens on loopback only, so a page
/// from another origin that rebinds its DNS name to 127.0.0.1 reaches nothing.
#[must_use]
pub fn is_loopback_host(host: &str) -> bool {
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split_once(']').map_or(rest, |(h, _)| h)
    } else {
        host.rsplit_once(':').map_or(host, |(h, port)| {
            if port.bytes().all(|b| b.is_ascii_digit()) {
                h
            } else {
                host
            }
        })
    };
    name.eq_ignore_ascii_case("localhost")
        || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// No token configured on the service.
    #[error(
        "this route needs a bearer token and none is configured on the service (auth.token_file or TELEHAPTIC_WEB_TOKEN)"
    )]
    NoTokenConfigured,
    /// No or a wrong `Authorization: Bearer` header.
    #[error("missing or wrong bearer token")]
    Unauthorised,
    /// Over the rate limit; retry after (s).
    #[error("too many requests; retry in {0:.2} s")]
    RateLimited(f64),
    /// A `Host` that is not this machine's loopback, while listening on loopback only.
    #[error(
        "Host {0:?} is not this machine's loopback (DNS rebinding?); use localhost or 127.0.0.1"
    )]
    ForeignHost(String),
}

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        let body = axum::Json(ErrorBody {
            error: self.to_string(),
        });
        match self {
            Refusal::NoTokenConfigured | Refusal::Unauthorised => (
                StatusCode::UNAUTHORIZED,
                [(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"))],
                body,
            )
                .into_response(),
            Refusal::ForeignHost(_) => (StatusCode::MISDIRECTED_REQUEST, body).into_response(),
            Refusal::RateLimited(wait_s) => {
                let retry = HeaderValue::from(wait_s.ceil().max(1.0) as u64);
                (
                    StatusCode::TOO_MANY_REQUESTS,
                    [(header::RETRY_AFTER, retry)],
                    body,
                )
                    .into_response()
            }
        }
    }
}

/// Equal bytes, in time that depends on the lengths only.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0_u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Security {
    /// A policy with `token` (if any) and the two rates; the recordings routes need the
    /// token and take the heavy rate until [`with_recordings`](Self::with_recordings).
    #[must_use]
    pub fn new(
        token: Option<String>,
        protect_status: bool,
        status_per_s: f64,
        heavy_per_s: f64,
    ) -> Self {
        Self {
            token,
            protect_status,
            status_limit: RateLimiter::new(status_per_s),
            heavy_limit: RateLimiter::new(heavy_per_s),
            recordings_limit: RateLimiter::new(heavy_per_s),
            recordings_total: RateLimiter::new(heavy_per_s),
            open_recordings: false,
        }
    }

    /// The same with the recordings routes' rate per client and for all clients together,
    /// and whether their read-only ones are open.
    #[must_use]
    pub fn with_recordings(mut self, per_s: f64, total_per_s: f64, open: bool) -> Self {
        self.recordings_limit = RateLimiter::new(per_s);
        self.recordings_total = RateLimiter::new(total_per_s);
        self.open_recordings = open;
        self
    }

    /// Whether a token is configured (for the startup log: never the token itself).
    #[must_use]
    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }

    /// Checks `Authorization: Bearer <token>`.
    ///
    /// # Errors
    /// [`Refusal::NoTokenConfigured`] or [`Refusal::Unauthorised`].
    pub fn authorise(&self, headers: &HeaderMap) -> Result<(), Refusal> {
        let Some(token) = &self.token else {
            return Err(Refusal::NoTokenConfigured);
        };
        let given = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .ok_or(Refusal::Unauthorised)?;
        if constant_time_eq(given.trim().as_bytes(), token.as_bytes()) {
            Ok(())
        } else {
            Err(Refusal::Unauthorised)
        }
    }
}

/// The client's address as rate limits count it ([`client_key`]; unspecified when the server
/// was not given connection info, as in tests that call the router directly).
#[must_use]
pub fn client_ip(req: &Request) -> IpAddr {
    req.extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map_or(IpAddr::V4(Ipv4Addr::UNSPECIFIED), |c| client_key(c.0.ip()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_bucket_allows_its_burst_then_its_rate() {
        let limiter = RateLimiter::new(10.0);
        let (ip, other) = ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let t0 = Instant::now();
        for _ in 0..10 {
            assert!(limiter.take(ip, t0).is_ok());
        }
        let wait = limiter.take(ip, t0).unwrap_err();
        assert!((wait - 0.1).abs() < 1e-9, "{wait}");
        assert!(limiter.take(other, t0).is_ok(), "clients are limited apart");
        // 0.25 s later: 2.5 tokens back, so two more requests and then a refusal.
        let t1 = t0 + Duration::from_millis(250);
        assert!(limiter.take(ip, t1).is_ok());
        assert!(limiter.take(ip, t1).is_ok());
        assert!(limiter.take(ip, t1).is_err());
    }

    #[test]
    fn the_client_table_stays_bounded() {
        let limiter = RateLimiter::new(1.0);
        let t0 = Instant::now();
        for i in 0..(MAX_CLIENTS as u32 + 100) {
            let _ = limiter.take(IpAddr::V4(Ipv4Addr::from(i)), t0);
        }
        let later = t0 + Duration::from_secs(5);
        let _ = limiter.take(IpAddr::V4(Ipv4Addr::from(u32::MAX)), later);
        assert!(limiter.buckets.lock().unwrap().len() <= MAX_CLIENTS);
    }

    #[test]
    fn loopback_is_one_client_and_ipv6_counts_by_its_64() {
        let key = |s: &str| client_key(s.parse().unwrap());
        assert_eq!(key("127.0.0.1"), key("127.200.3.4"));
        assert_eq!(key("::1"), key("127.0.0.1"));
        assert_eq!(key("::ffff:10.0.0.7"), key("10.0.0.7"));
        assert_ne!(key("10.0.0.7"), key("10.0.0.8"));
        assert_eq!(key("2001:db8:1:2::5"), key("2001:db8:1:2:ffff::9"));
        assert_ne!(key("2001:db8:1:2::5"), key("2001:db8:1:3::5"));
    }

    #[test]
    fn only_loopback_hosts_pass_the_host_check() {
        for ok in [
            "localhost",
            "localhost:8080",
            "127.0.0.1:8080",
            "127.0.0.1",
            "[::1]:8080",
            "[::1]",
            "LOCALHOST:1",
        ] {
            assert!(is_loopback_host(ok), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "evil.example",
            "10.0.0.1:8080",
            "localhost.evil.example",
            "[2001:db8::1]:80",
            "",
        ] {
            assert!(!is_loopback_host(bad), "{bad}");
        }
    }

    #[test]
    fn only_the_exact_bearer_token_passes() {
        let s = Security::new(Some("correct-horse-battery".into()), false, 1.0, 1.0);
        let headers = |v: &str| {
            let mut h = HeaderMap::new();
            h.insert(header::AUTHORIZATION, v.parse().unwrap());
            h
        };
        assert_eq!(
            s.authorise(&headers("Bearer correct-horse-battery")),
            Ok(())
        );
        for bad in [
            "Bearer correct-horse-batter",
            "Bearer ",
            "Basic correct-horse-battery",
            "correct-horse-battery",
        ] {
            assert_eq!(
                s.authorise(&headers(bad)),
                Err(Refusal::Unauthorised),
                "{bad}"
            );
        }
        assert_eq!(s.authorise(&HeaderMap::new()), Err(Refusal::Unauthorised));
        let none = Security::new(None, false, 1.0, 1.0);
        assert_eq!(
            none.authorise(&headers("Bearer anything-at-all")),
            Err(Refusal::NoTokenConfigured)
        );
    }
}
