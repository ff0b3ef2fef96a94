// the login form: the console's users file decides, the cookie carries the login
"use strict";

header();
document.getElementById("login").addEventListener("submit", async e => {
  e.preventDefault();
  const error = document.getElementById("error");
  error.textContent = "";
  try {
    await postJSON("/api/login", {user: document.getElementById("user").value,
                                  password: document.getElementById("password").value});
    const next = new URLSearchParams(location.search).get("next") || "/";
    location.href = next.startsWith("/") ? next : "/";
  } catch (err) {
    error.textContent = err.message;
  }
});
