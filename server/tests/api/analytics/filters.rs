//! The filters every analytics endpoint takes: a bad value is a 400 naming it.

use crate::helpers::*;
use reqwest::StatusCode;

#[tokio::test]
async fn bad_filters_are_400_naming_the_parameter() {
    let app = spawn_app().await;
    let admin = app.login_demo(ADMIN).await;
    for (path, field) in [
        ("/api/v1/analytics/classification?cohort=abc", "cohort"),
        ("/api/v1/analytics/classification?from=last-week", "from"),
        ("/api/v1/analytics/reflex?to=2025-13-01T00:00:00Z", "to"),
        ("/api/v1/analytics/clonus?site=NOT%20A%20SITE", "site"),
        ("/api/v1/analytics/clonus?study=0", "study"),
        (
            "/api/v1/analytics/learning-curves?per_trainee=maybe",
            "per_trainee",
        ),
        ("/api/v1/analytics/likert", "instrument"),
        (
            "/api/v1/analytics/likert?instrument=1&group_by=shoe_size",
            "group_by",
        ),
        ("/api/v1/analytics/ttest?instrument=1&a=x&b=y", "item"),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&alternative=sideways",
            "alternative",
        ),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&alpha=1.5",
            "alpha",
        ),
        (
            "/api/v1/analytics/ttest?instrument=1&item=q&a=x&b=y&group_by=site,degree",
            "group_by",
        ),
        ("/api/v1/analytics/classification?colour=blue", "colour"),
        (
            "/api/v1/exports/trials.csv?count_only=perhaps",
            "count_only",
        ),
    ] {
        let (code, f) = error_of(admin.get(path).await, StatusCode::BAD_REQUEST).await;
        assert_eq!(
            (code.as_str(), f.as_deref()),
            ("invalid_parameter", Some(field)),
            "{path}"
        );
    }
    for (path, field) in [
        (
            "/api/v1/analytics/classification?cohort=999",
            Some("cohort"),
        ),
        (
            "/api/v1/analytics/classification?site=nowhere",
            Some("site"),
        ),
        ("/api/v1/analytics/classification?study=999", Some("study")),
        (
            "/api/v1/analytics/likert?instrument=999",
            Some("instrument"),
        ),
        ("/api/v1/exports/bogus.csv", Some("path")),
    ] {
        let (code, f) = error_of(admin.get(path).await, StatusCode::NOT_FOUND).await;
        assert_eq!(
            (code.as_str(), f.as_deref()),
            ("not_found", field),
            "{path}"
        );
    }
}
